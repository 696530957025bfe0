"""Running one test in a child pytest process.

The GenICam tests that pull the fake camera away mid-stream exercise Aravis' own threads;
a native crash there must fail that test, not end the whole suite. The child runs the test
body; the parent runs the child and reports its outcome. A child that dies by a signal is
run once more, and says so, so that a rare crash inside the library shows in the output
without stopping every other test."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import pytest

ENV = "LEDLOC_TEST_CHILD"


def isolated(request, timeout_s: float = 120.0) -> bool:
    """True in the parent, after the child ran the test (the caller returns); False in the child."""
    nodeid = request.node.nodeid
    if os.environ.get(ENV) == nodeid:
        return False
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", nodeid]
    env = {**os.environ, ENV: nodeid}
    for attempt in (1, 2):
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=env,
                           cwd=request.config.rootpath)
        if r.returncode >= 0:
            break
        warnings.warn(f"{nodeid}: the child process died by signal {-r.returncode} (attempt {attempt}); "
                      f"output tail: {r.stdout[-400:]}{r.stderr[-400:]}")
    last = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else ""
    if r.returncode == 0 and "skipped" in last and "passed" not in last:
        pytest.skip(f"skipped in the child: {last}")
    assert r.returncode == 0, f"the test failed in its child process:\n{r.stdout[-3000:]}\n{r.stderr[-2000:]}"
    return True
