"""Staging of the click commands a plugin adds, so that no plugin can replace a command.

A ``cod_register_commands`` hook receives a :class:`CommandCollector` standing in for the real
``cod`` group: it looks like the group (its ``commands`` holds the existing commands, with every
sub-group wrapped in a collector too, so ``cli.commands["bench"].command(...)`` works), but
``add_command`` (and so ``@cli.command`` / ``@cli.group``) only records ``(path, command)``. The
manager then applies a plugin's additions with :func:`apply_additions`, which refuses any path
that already exists in the real tree: the command registered first (built-ins first) stays.
"""

from __future__ import annotations

from dataclasses import dataclass

import click


@dataclass(frozen=True, kw_only=True)
class CommandAddition:
    """One command a plugin asked to add.

    Attributes:
        path: command names from the root group to the new command (``("bench", "detectors")``).
        command: the click command or group.
    """

    path: tuple[str, ...]
    command: click.Command

    @property
    def display(self) -> str:
        """The command as a user types it (``cod bench detectors``)."""
        return " ".join(("cod", *self.path))


class CommandCollector(click.Group):
    """A stand-in for a click group that records additions instead of making them.

    Args:
        target: the real group this collector stands for.
        path: command names from the root group to ``target`` (empty for the root).
        additions: the shared list every collector of one hook call appends to.
    """

    def __init__(
        self, *, target: click.Group, path: tuple[str, ...], additions: list[CommandAddition]
    ) -> None:
        super().__init__(name=target.name, help=target.help)
        self.command_class = target.command_class
        self.group_class = target.group_class
        self._path = path
        self._additions = additions
        self.commands = {
            name: (
                CommandCollector(target=command, path=(*path, name), additions=additions)
                if isinstance(command, click.Group)
                else command
            )
            for name, command in target.commands.items()
        }
        #: what ``commands`` held before the hook ran, to catch direct ``commands[...] = ...``
        self._snapshot = dict(self.commands)

    def add_command(self, cmd: click.Command, name: str | None = None) -> None:
        """Record ``cmd`` under ``name`` (default: its own name); the real group is untouched."""
        name = name or cmd.name
        if name is None:
            raise TypeError("Command has no name.")
        self._additions.append(CommandAddition(path=(*self._path, name), command=cmd))

    def requested(self) -> list[CommandAddition]:
        """Everything asked of this collector and its sub-collectors, in the order asked, then
        commands put straight into ``commands`` (bypassing ``add_command``)."""
        return [*self._additions, *self._direct_assignments()]

    def _direct_assignments(self) -> list[CommandAddition]:
        found = [
            CommandAddition(path=(*self._path, name), command=command)
            for name, command in self.commands.items()
            if self._snapshot.get(name) is not command
        ]
        for command in self._snapshot.values():
            if isinstance(command, CommandCollector):
                found.extend(command._direct_assignments())
        return found


def apply_additions(root: click.Group, additions: list[CommandAddition]) -> list[str]:
    """Add each command to the real tree under ``root`` unless its path is taken.

    Returns:
        one message per refused addition (the path exists, or its parent is not a group).
    """
    refused = []
    for addition in additions:
        group: click.Command | None = root
        for name in addition.path[:-1]:
            group = group.commands.get(name) if isinstance(group, click.Group) else None
        name = addition.path[-1]
        if not isinstance(group, click.Group):
            refused.append(f"{addition.display}: {' '.join(addition.path[:-1])!r} is not a group")
        elif name in group.commands:
            refused.append(f"command {addition.display!r} already exists; not replaced")
        else:
            group.add_command(addition.command, name)
    return refused
