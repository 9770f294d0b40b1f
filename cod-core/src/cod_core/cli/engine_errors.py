"""One-line errors of ``cod train`` and ``cod predict``: bad input becomes ``Error: <line>`` and
exit status 1, never a traceback. Under torchrun, each process of ``cod train`` names its rank
(all but rank 0), and a process whose collective fails because another process stopped says so
in one line (the other process's own message is the one that matters)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import NoReturn

import click

from cod_core.errors import CodInputError, TrainingDivergedError, UnknownPluginError

__all__ = ["fail", "input_errors", "lost_peer"]


def fail(message: str) -> NoReturn:
    raise click.ClickException(message)


def _rank_prefix() -> str:
    rank = int(os.environ.get("RANK", "0")) if "WORLD_SIZE" in os.environ else 0
    return f"rank {rank}: " if rank else ""


#: what gloo's messages say when the process at the other end of a connection is gone
_GLOO_LOST = ("Connection closed by peer", "Connection reset by peer", "Broken pipe")


def lost_peer(err: BaseException) -> bool:
    """Whether ``err`` is a collective failing because another process of the run stopped:
    torch's distributed errors (NCCL's, the store's), and gloo's lost connections (gloo raises
    them as a plain RuntimeError)."""
    import torch.distributed as dist

    if isinstance(err, dist.DistError):
        return True
    return isinstance(err, RuntimeError) and any(text in str(err) for text in _GLOO_LOST)


@contextmanager
def input_errors() -> Iterator[None]:
    """Turn the engine's input errors, unreadable files and a diverged training into one-line
    click errors; under torchrun, also a collective that lost another process."""
    prefix = _rank_prefix()
    try:
        yield
    except (CodInputError, UnknownPluginError, TrainingDivergedError) as err:
        fail(prefix + (str(err).splitlines()[0] if str(err) else type(err).__name__))
    except OSError as err:
        where = f"{err.filename}: " if getattr(err, "filename", None) else ""
        fail(f"{prefix}{where}{err.strerror or err}")
    except Exception as err:
        if "WORLD_SIZE" in os.environ and lost_peer(err):
            fail(f"{prefix}stopped: another process of this run stopped first ({type(err).__name__}"
                 " in a collective)")  # fmt: skip
        raise
