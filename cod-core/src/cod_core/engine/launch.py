"""``python -m cod_core.engine.launch [torchrun options] -m MODULE ...``: torchrun, except that a
failed process ends the launch with one line instead of torch's failure report.

torchrun answers a worker that exits non-zero with an uncaught ``ChildFailedError``: a
traceback of the launcher and a multi-line report per process, below the worker's own message
(``cod train``'s one-line ``Error: ...``). Here the report becomes one line naming the first
failed rank, and the exit status is that process's (its signal as ``128 + N``), so a caller
can tell an interrupted training (130) from a failed one.
"""

from __future__ import annotations

import signal
import sys

__all__ = ["launch"]


def _status(exitcode: int) -> int:
    return 128 - exitcode if exitcode < 0 else exitcode


def _describe(exitcode: int) -> str:
    if exitcode >= 0:
        return f"exited with status {exitcode}"
    try:
        return f"was killed by {signal.Signals(-exitcode).name}"
    except ValueError:
        return f"was killed by signal {-exitcode}"


def launch(argv: list[str]) -> int:
    """Run torchrun with ``argv``; the exit status of the launch."""
    import logging

    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError
    from torch.distributed.run import parse_args, run

    # its "sending closing signal" and "failed (exitcode: N)" lines say what the line below does
    logging.getLogger("torch.distributed.elastic").setLevel(logging.CRITICAL)
    try:
        run(parse_args(argv))
    except ChildFailedError as err:
        rank, failure = err.get_first_failure()
        others = len(err.failures) - 1
        more = (
            f" ({others} more process{'es' if others > 1 else ''} stopped with it)"
            if others
            else ""
        )
        print(f"torchrun: the process of rank {rank} {_describe(failure.exitcode)}{more};"
              " its message is above", file=sys.stderr)  # fmt: skip
        return _status(failure.exitcode) or 1
    return 0


if __name__ == "__main__":
    sys.exit(launch(sys.argv[1:]))
