"""The README's test command is what CI runs: ``.ci/run`` extracts it, it installs nox into the
project's ``.venv`` (never the system interpreter), it runs every default nox session, the
``tests`` session runs the learning gate too, and the gate marks three real slow tests."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RUN_LINE = 'bash -euo pipefail -c "$command"'


def _noxfile_constant(name: str) -> object:
    """A literal module-level constant of noxfile.py (nox itself is not installed in tests)."""
    tree = ast.parse((ROOT / "noxfile.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                if ast.unparse(target) == name:
                    return ast.literal_eval(node.value)
    raise AssertionError(f"noxfile.py defines no {name}")


@pytest.fixture(scope="module")
def test_command(tmp_path_factory: pytest.TempPathFactory) -> str:
    """The command ``.ci/run`` would run, extracted by ``.ci/run`` itself (its last line swapped
    for a print)."""
    if shutil.which("bash") is None:
        pytest.skip("bash is not available")
    copy = tmp_path_factory.mktemp("ci")
    (copy / ".ci").mkdir()
    shutil.copyfile(ROOT / "README.md", copy / "README.md")
    script = (ROOT / ".ci" / "run").read_text()
    assert script.rstrip().endswith(RUN_LINE), ".ci/run no longer ends by running the command"
    (copy / ".ci" / "run").write_text(script.replace(RUN_LINE, 'printf "%s\\n" "$command" >&2'))
    done = subprocess.run(
        ["bash", str(copy / ".ci" / "run")], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    command = done.stderr.strip()
    assert done.stdout.strip() == f"+ {command}" and "\n" not in command
    return command


def test_nox_goes_into_the_venv_not_the_system_python(test_command: str) -> None:
    steps = [step.strip() for step in test_command.split("&&")]
    assert steps[0] == "python3 -m venv .venv"
    assert steps[1].startswith(".venv/bin/pip install") and "-c constraints.txt" in steps[1]
    assert steps[2].startswith(".venv/bin/nox -s ")
    assert "python3 -m pip" not in test_command


def _session_source(name: str) -> str:
    """The source of the nox session function ``name`` in noxfile.py."""
    text = (ROOT / "noxfile.py").read_text()
    for node in ast.parse(text).body:
        if isinstance(node, ast.FunctionDef) and node.name == name:
            return ast.get_source_segment(text, node) or ""
    raise AssertionError(f"noxfile.py defines no session {name}")


def test_ci_runs_every_default_session(test_command: str) -> None:
    listed = test_command.split(".venv/bin/nox -s ", 1)[1].split()
    assert set(listed) == set(_noxfile_constant("nox.options.sessions"))
    # the learning gate runs inside `tests`, beside the fast suite
    assert "tests" in listed
    assert 'f"not slow or {LEARNING_GATE_MARKER}"' in _session_source("tests")


#: a pytest plugin (written next to the test) that prints each collected test marked with the
#: gate's marker, and whether it is also marked slow: one collection instead of one per expression
_GATE_LISTER = """
def pytest_collection_modifyitems(config, items):
    marker = config.getoption("gate_marker")
    for item in items:
        if item.get_closest_marker(marker):
            slow = "slow" if item.get_closest_marker("slow") else "fast"
            print("GATE", slow, item.nodeid)


def pytest_addoption(parser):
    parser.addoption("--gate-marker")
"""


def test_learning_gate_names_real_slow_tests(tmp_path) -> None:
    marker = _noxfile_constant("LEARNING_GATE_MARKER")
    (tmp_path / "gate_lister.py").write_text(_GATE_LISTER)
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
         "-p", "gate_lister", f"--gate-marker={marker}"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")]))},
        timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    listed = [line.split() for line in done.stdout.splitlines() if line.startswith("GATE ")]
    gate = sorted(nodeid for _, _, nodeid in listed)
    assert all(kind == "slow" for _, kind, _ in listed), listed  # every gate test is a slow test
    assert len(gate) == 3, gate
    names = " ".join(gate)
    assert "anchor_detector" in names and "centre_detector" in names and "rtdetr" in names
