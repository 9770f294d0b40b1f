"""Hook specifications of the ``cod`` plugin system.

A plugin is a module (or object) listed under the ``cod`` entry-point group whose functions
are named after these hooks. Either decorate them with :data:`cod_core.plugins.hookimpl` or just
name them ``cod_<hook>``: the manager takes every ``cod_``-prefixed function as an
implementation and rejects one whose name is not a hook below (a misspelled hook fails loudly).
Each hook receives a ``register`` callback (llm's ``register_models`` style) or the ``cod`` click
group, never global state.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    import click

    from cod_core.plugins.specs import DatasetSpec, DetectorSpec

hookspec = pluggy.HookspecMarker("cod")


@hookspec
def cod_register_detectors(register: Callable[[DetectorSpec], None]) -> None:
    """Register 3D detectors.

    Call ``register(DetectorSpec(...))`` once per detector. The spec's ``build(preset,
    class_names, **overrides)`` must return an ``nn.Module`` satisfying
    :class:`cod_core.detector.Detector3D`; presets are data (``tiny`` for CPU, ``kitti`` with the
    published layer plan). Names must be unique across all plugins: a name an earlier plugin
    took (built-ins come first) is refused and recorded against the later plugin (``cod plugins``).
    Registration is collected first: a hook that raises registers nothing.
    """


@hookspec
def cod_register_datasets(register: Callable[[DatasetSpec], None]) -> None:
    """Register dataset adapters.

    Call ``register(DatasetSpec(...))`` once per dataset. The spec's ``build(root, split,
    **options)`` returns a sequence of :class:`cod_core.structures.Frame` (indexable, with len).
    """


@hookspec
def cod_register_commands(cli: click.Group) -> None:
    """Add click commands or groups to the ``cod`` command (``cli.add_command(...)``).

    ``cli`` stands in for the ``cod`` group: ``@cli.command``, ``cli.add_command`` and
    ``cli.commands["bench"].command(...)`` work, and the commands are added after the hook
    returns. A command that exists already (``cod eval``, or an earlier plugin's) is never
    replaced; the clash is recorded against this plugin.
    """
