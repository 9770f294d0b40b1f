"""Run jobs in child processes (``spawn``), at most ``parallel`` at a time, one thread each.

Each job is a module-level function called in a fresh interpreter; its exception becomes a
one-line message in ``<workdir>/<job>.error`` and a :class:`JobFailedError` in the parent. On Ctrl-C
(or a failed job) the parent stops every child it started, by its own process handles: SIGTERM,
which a training answers by saving its checkpoint after the current step, then SIGKILL after a
grace period; only artefacts written atomically stay behind. A SIGTERM to the parent (``kill``,
a batch system's time limit) counts as Ctrl-C. On Linux a child also gets SIGTERM when the parent
dies without cleaning up (SIGKILL), so no orphaned training keeps a core busy.
"""

from __future__ import annotations

import ctypes
import importlib
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: how long a stopped child may take to save its checkpoint before it is killed
STOP_GRACE_SECONDS = 60.0


class JobFailedError(RuntimeError):
    """A child job raised; the message is its error line."""


@dataclass(frozen=True, kw_only=True)
class Job:
    """``function`` is ``"package.module:name"``; it is called as ``function(**kwargs)``."""

    name: str
    function: str
    kwargs: dict[str, Any] = field(default_factory=dict)


#: ``prctl`` option: the signal a process gets when its parent thread exits (linux/prctl.h)
_PR_SET_PDEATHSIG = 1


def request_parent_death_signal() -> bool:
    """Linux: ask the kernel for SIGTERM when this process's parent dies (also by SIGKILL).
    False where that is not available or was refused."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _die_with_parent(parent_pid: int) -> None:
    request_parent_death_signal()
    if os.getppid() != parent_pid:  # the parent died before the request was made
        os.kill(os.getpid(), signal.SIGTERM)


@contextmanager
def _sigterm(handler: Any) -> Iterator[None]:
    """``handler`` answers SIGTERM inside the block (main thread only); the previous one after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        if previous is not None:  # None: a handler installed from C, which cannot be restored
            signal.signal(signal.SIGTERM, previous)


def _interrupt(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt


def run_forwarding_sigterm(command: Sequence[str]) -> int:
    """Run ``command`` (e.g. torchrun) to its end and return its exit status. A SIGTERM to this
    process is passed on to it and waited for, then raises KeyboardInterrupt; on Linux the
    command also gets SIGTERM should this process die first."""
    preexec = request_parent_death_signal if sys.platform.startswith("linux") else None
    # preexec_fn: safe here, no other threads start before
    process = subprocess.Popen(list(command), preexec_fn=preexec)
    forwarded: list[int] = []

    def forward(signum: int, _frame: Any) -> None:
        forwarded.append(signum)
        process.send_signal(signum)

    with _sigterm(forward):
        status = process.wait()
    if forwarded:
        raise KeyboardInterrupt
    return status


def _child(
    function: str, kwargs: dict[str, Any], error_file: str, threads: int, parent_pid: int
) -> None:
    _die_with_parent(parent_pid)
    from cod_core.engine.threads import set_thread_pools

    set_thread_pools(threads)
    module, _, name = function.partition(":")
    try:
        getattr(importlib.import_module(module), name)(**kwargs)
    except KeyboardInterrupt:
        raise SystemExit(130) from None
    except BaseException as exc:  # reported to the parent as one line
        Path(error_file).write_text(
            f"{type(exc).__name__}: {exc}\n\n{traceback.format_exc()}", encoding="utf-8"
        )
        raise SystemExit(1) from None


def run_jobs(
    jobs: Sequence[Job],
    *,
    workdir: Path,
    parallel: int = 2,
    threads: int = 1,
    on_poll: Callable[[dict[str, str]], None] | None = None,
    on_done: Callable[[Job], None] | None = None,
    poll_seconds: float = 0.5,
) -> None:
    """Run ``jobs`` in order, ``parallel`` at a time; ``on_poll({name: state})`` twice a second,
    ``on_done(job)`` in the parent as each job succeeds.

    Raises:
        JobFailedError: a job raised (the other running jobs are stopped first).
    """
    workdir.mkdir(parents=True, exist_ok=True)
    context = multiprocessing.get_context("spawn")
    pending = list(jobs)
    running: dict[str, tuple[Job, Any]] = {}
    state = {job.name: "waiting" for job in jobs}
    with _sigterm(_interrupt):
        try:
            while pending or running:
                while pending and len(running) < max(1, parallel):
                    job = pending.pop(0)
                    error_file = workdir / f"{job.name}.error"
                    error_file.unlink(missing_ok=True)
                    process = context.Process(
                        target=_child,
                        args=(job.function, job.kwargs, str(error_file), threads, os.getpid()),
                        name=f"cod-{job.name}",
                    )
                    process.start()
                    running[job.name] = (job, process)
                    state[job.name] = "running"
                for name, (job, process) in list(running.items()):
                    if process.exitcode is None:
                        continue
                    del running[name]
                    if process.exitcode != 0:
                        error_file = workdir / f"{name}.error"
                        detail = (
                            error_file.read_text(encoding="utf-8").splitlines()[0]
                            if error_file.is_file()
                            else f"exited with status {process.exitcode}"
                        )
                        if process.exitcode == 130:
                            raise KeyboardInterrupt
                        raise JobFailedError(f"{name}: {detail} (details: {error_file})")
                    state[name] = "done"
                    if on_done is not None:
                        on_done(job)
                if on_poll is not None:
                    on_poll(dict(state))
                if running:
                    time.sleep(poll_seconds)
        finally:
            # a second SIGTERM must not cut this short (the children would be left running)
            with _sigterm(signal.SIG_IGN):
                _stop(list(running.values()))


def _stop(running: list[tuple[Job, Any]]) -> None:
    """SIGTERM to each running child (a training stops after its current step and saves its
    checkpoint), SIGKILL to any still alive after the grace period."""
    for _job, process in running:
        if process.exitcode is None:
            process.terminate()
    for _job, process in running:
        process.join(timeout=STOP_GRACE_SECONDS)
        if process.exitcode is None:
            process.kill()
            process.join()
