"""Test helpers for plugin authors and COD's own suite (a pytest plugin: ``pytest11`` entry point).

Fixture ``cod_plugin``: ``cod_plugin(obj, name="x")`` registers a plugin object for one test and
removes it afterwards.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from cod_core.plugins.manager import registry


@pytest.fixture
def cod_plugin() -> Iterator[Callable[..., None]]:
    """Register plugin objects for the duration of one test."""
    names: list[str] = []

    def register(plugin: object, *, name: str = "test-plugin") -> None:
        registry().register(plugin, name=name)
        names.append(name)

    yield register
    for name in reversed(names):
        registry().unregister(name)


def toy_frames(n: int, **options: object) -> list:  # re-export for plugin authors' tests
    """Small in-memory frames; see :func:`cod_core.toy_data.toy_frames`."""
    from cod_core.toy_data import toy_frames as _toy_frames

    return _toy_frames(n, **options)  # type: ignore[arg-type]
