"""The README's two commands are real, and CI runs the README's test command verbatim."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _commands():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Two commands", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```sh\n(.+?)\n```", section)


def test_readme_gives_a_station_command_and_a_test_command():
    station, tests = _commands()
    assert "pip install ." in station and "ledloc-gui --sim" in station
    assert "'.[test]'" in tests and "pytest" in tests
    assert station.startswith("python3 -m venv") and tests.startswith("python3 -m venv")


def test_ci_runs_exactly_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    _, tests = _commands()
    assert tests in ci.splitlines()
    assert "QT_QPA_PLATFORM=offscreen" in ci
    assert "rm -rf .venv" in ci
