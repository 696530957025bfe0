"""Running a test step in a private network namespace that has only loopback.

GigE Vision discovery broadcasts on every interface; inside its own namespace a test's
discovery reaches the fake camera on loopback and nothing else."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap

import pytest


def run_isolated(code: str, timeout_s: float = 90.0) -> subprocess.CompletedProcess:
    """Run Python code with only a loopback interface; skip the test where that is not allowed."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.skip("unshare and ip (util-linux, iproute2) are needed to isolate GigE discovery")
    probe = subprocess.run(["unshare", "--net", "true"], capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"cannot make a private network namespace here: {probe.stderr.strip()}")
    script = textwrap.dedent(code)
    cmd = ["unshare", "--net", "sh", "-c", 'ip link set lo up && exec "$0" -c "$1"', sys.executable, script]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
