"""``cod run``'s child processes: a failed job's one-line error, and no child outlives its parent
(a SIGTERM to the parent stops the children as Ctrl-C does; a SIGKILLed parent's children get
SIGTERM from the kernel on Linux)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from cod_core.benchmark.processes import Job, JobFailedError, run_jobs

HERE = Path(__file__).parent


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by its new parent) counts as gone
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.is_file() and stat.read_text().split(") ")[-1].startswith("Z"))


def _wait_for(predicate, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.1)
    return predicate()


def test_failed_job_is_one_line_error(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(HERE))  # the spawned child inherits sys.path
    job = Job(name="broken", function="process_jobs:fail", kwargs={"message": "bad frame 7"})
    with pytest.raises(JobFailedError, match=r"^broken: ValueError: bad frame 7 \(details: "):
        run_jobs([job], workdir=tmp_path, poll_seconds=0.05)
    assert "Traceback" in (tmp_path / "broken.error").read_text(encoding="utf-8")


def _start_parent(tmp_path: Path) -> tuple[subprocess.Popen, list[int]]:
    """A parent process running two long jobs; returns it and its children's ids."""
    pid_files = [tmp_path / f"child{i}.pid" for i in range(2)]
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(HERE)!r})
        from pathlib import Path
        from cod_core.benchmark.processes import Job, run_jobs
        jobs = [Job(name=f"wait{{i}}", function="process_jobs:record_pid_and_wait",
                    kwargs={{"pid_file": p, "seconds": 120.0}})
                for i, p in enumerate({[str(p) for p in pid_files]!r})]
        try:
            run_jobs(jobs, workdir=Path({str(tmp_path)!r}), parallel=2, poll_seconds=0.05)
        except KeyboardInterrupt:
            sys.exit(130)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script])
    assert _wait_for(lambda: all(p.is_file() for p in pid_files), 60), "children did not start"
    return parent, [int(p.read_text()) for p in pid_files]


def _start_forwarding_parent(tmp_path: Path) -> tuple[subprocess.Popen, list[int]]:
    """A parent running a command through run_forwarding_sigterm (as a torchrun training is
    run); returns it and the command's process id."""
    pid_file = tmp_path / "command.pid"
    command = [
        sys.executable,
        "-c",
        f"import sys; sys.path.insert(0, {str(HERE)!r}); import process_jobs; "
        f"process_jobs.record_pid_and_wait(pid_file={str(pid_file)!r}, seconds=120.0)",
    ]
    script = textwrap.dedent(f"""
        import sys
        from cod_core.benchmark.processes import run_forwarding_sigterm
        try:
            run_forwarding_sigterm({command!r})
        except KeyboardInterrupt:
            sys.exit(130)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script])
    assert _wait_for(pid_file.is_file, 60), "the command did not start"
    return parent, [int(pid_file.read_text())]


#: the two ways cod run starts processes: child jobs (run_jobs), and a command a job runs
#: (run_forwarding_sigterm, as torchrun is run for a --devices N training)
STARTS = pytest.mark.parametrize(
    "start", [_start_parent, _start_forwarding_parent], ids=["jobs", "command"]
)


@STARTS
def test_sigterm_to_parent_stops_its_processes(tmp_path, start):
    parent, pids = start(tmp_path)
    try:
        parent.send_signal(signal.SIGTERM)
        assert parent.wait(timeout=30) == 130  # handled as Ctrl-C, not a silent death
        assert _wait_for(lambda: not any(_alive(p) for p in pids), 10)
    finally:
        for pid in pids:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


@STARTS
@pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="prctl(PR_SET_PDEATHSIG) is Linux's"
)
def test_processes_of_a_killed_parent_end(tmp_path, start):
    parent, pids = start(tmp_path)
    try:
        parent.send_signal(signal.SIGKILL)  # no cleanup in the parent at all
        parent.wait(timeout=30)
        assert _wait_for(lambda: not any(_alive(p) for p in pids), 10)
    finally:
        for pid in pids:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
