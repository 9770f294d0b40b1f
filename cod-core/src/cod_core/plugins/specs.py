"""What plugins register: detector and dataset specifications."""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cod_core.detector import Detector3D
    from cod_core.structures.frame import Frame

_NAME = re.compile(r"^[a-z0-9][a-z0-9_.-]*$")


def _check_name(kind: str, name: str) -> None:
    if not _NAME.match(name):
        raise ValueError(
            f"{kind} name {name!r} must be lower-case letters, digits, '-', '_' or '.'"
        )


@dataclass(frozen=True, kw_only=True)
class DetectorSpec:
    """A registered 3D detector.

    Attributes:
        name: unique name (``pointpillars``), used on the command line.
        description: one line for ``cod detectors``.
        presets: named presets, each a mapping of constructor options; at least ``tiny``.
        build: ``build(preset: str, class_names: Sequence[str], **overrides) -> Detector3D``.
        plugin: the distribution that registered it (filled in by the manager).
    """

    name: str
    description: str
    presets: Mapping[str, Mapping[str, Any]]
    build: Callable[..., Detector3D]
    plugin: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        _check_name("detector", self.name)
        if "tiny" not in self.presets:
            raise ValueError(f"detector {self.name!r} must define a 'tiny' preset")
        object.__setattr__(self, "presets", MappingProxyType(dict(self.presets)))

    def create(
        self,
        preset: str = "tiny",
        class_names: Sequence[str] = ("Car", "Pedestrian", "Cyclist"),
        **overrides: Any,
    ) -> Detector3D:
        """Build the detector, with a clear error for an unknown preset."""
        if preset not in self.presets:
            raise KeyError(
                f"detector {self.name!r} has no preset {preset!r}; presets: {', '.join(sorted(self.presets))}"
            )
        return self.build(preset, tuple(class_names), **overrides)


@dataclass(frozen=True, kw_only=True)
class DatasetSpec:
    """A registered dataset adapter.

    Attributes:
        name: unique name (``kitti``, ``dair-v2x-i``).
        description: one line for ``cod datasets``.
        build: ``build(root, split, **options) -> Sequence[Frame]``.
        splits: the split names the adapter knows (informational).
        plugin: the distribution that registered it (filled in by the manager).
    """

    name: str
    description: str
    build: Callable[..., Sequence[Frame]]
    splits: tuple[str, ...] = ("train", "val", "test")
    plugin: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        _check_name("dataset", self.name)
