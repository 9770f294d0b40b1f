"""Job functions for ``tests/run/test_processes.py`` (importable in a spawned child)."""

from __future__ import annotations

import os
import time
from pathlib import Path


def record_pid_and_wait(*, pid_file: str, seconds: float) -> None:
    """Write this process's id into ``pid_file`` (atomically), then sleep ``seconds``."""
    tmp = Path(pid_file + ".tmp")
    tmp.write_text(str(os.getpid()), encoding="utf-8")
    os.replace(tmp, pid_file)
    time.sleep(seconds)


def fail(*, message: str) -> None:
    raise ValueError(message)
