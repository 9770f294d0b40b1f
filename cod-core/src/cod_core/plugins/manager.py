"""The plugin manager: loads ``cod`` entry points lazily and once, and keeps the registries.

- Entry points of the group ``cod`` are imported on the first query, not at import time.
- A plugin that fails to import, or whose hook raises, is recorded with its error (``cod plugins``
  shows it) and the other plugins keep working.
- ``COD_DISABLE_PLUGIN_AUTOLOAD=1`` skips entry points; ``COD_PLUGINS=mod_a,mod_b`` then names
  modules to load explicitly (as pytest's ``PYTEST_DISABLE_PLUGIN_AUTOLOAD`` / ``-p``).
- Functions named ``cod_*`` are hook implementations even without the marker; one that names no
  hook is rejected (:class:`pluggy.PluginValidationError`).
"""

from __future__ import annotations

import importlib
import os
import threading
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any

import pluggy

from cod_core.errors import UnknownPluginError
from cod_core.plugins import hookspecs
from cod_core.plugins.specs import DatasetSpec, DetectorSpec

PROJECT = "cod"
ENTRY_POINT_GROUP = "cod"
hookimpl = pluggy.HookimplMarker(PROJECT)


@dataclass(kw_only=True)
class PluginInfo:
    """One plugin as ``cod plugins`` lists it."""

    name: str
    distribution: str
    version: str
    hooks: list[str] = field(default_factory=list)
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "distribution": self.distribution,
            "version": self.version,
            "hooks": self.hooks,
            "error": self.error,
        }


class CodPluginManager(pluggy.PluginManager):
    """A pluggy manager that also accepts unmarked ``cod_``-prefixed functions as hook impls."""

    def __init__(self) -> None:
        super().__init__(PROJECT)
        self.add_hookspecs(hookspecs)

    def parse_hookimpl_opts(self, plugin: object, name: str) -> pluggy.HookimplOpts | None:
        opts = super().parse_hookimpl_opts(plugin, name)
        if opts is None and name.startswith("cod_") and callable(getattr(plugin, name, None)):
            return {}  # type: ignore[typeddict-item]  # pluggy fills the defaults
        return opts


def _error_line(exc: BaseException) -> str:
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if not f.filename.startswith("<")]
    where = f" ({frames[-1].filename}:{frames[-1].lineno})" if frames else ""
    return f"{type(exc).__name__}: {exc}{where}"


class PluginRegistry:
    """Plugins and what they registered. Use the module functions for the process-wide instance."""

    def __init__(self, *, autoload: bool | None = None) -> None:
        if autoload is None:
            autoload = not os.environ.get("COD_DISABLE_PLUGIN_AUTOLOAD")
        self._autoload = autoload
        self._manager = CodPluginManager()
        self._infos: dict[str, PluginInfo] = {}
        self._loaded = False
        self._lock = threading.RLock()
        self._detectors: dict[str, DetectorSpec] | None = None
        self._datasets: dict[str, DatasetSpec] | None = None

    # ------------------------------------------------------------------ loading
    def _load_once(self) -> None:
        with self._lock:
            if self._loaded:
                return
            self._loaded = True
            if self._autoload:
                for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
                    dist = ep.dist.name if ep.dist is not None else "(unknown)"
                    version = ep.dist.version if ep.dist is not None else ""
                    self._load_plugin(
                        lambda ep=ep: ep.load(), name=ep.name, distribution=dist, version=version
                    )
            for module in filter(
                None, (m.strip() for m in os.environ.get("COD_PLUGINS", "").split(","))
            ):
                self._load_plugin(
                    lambda m=module: importlib.import_module(m),
                    name=module,
                    distribution="(COD_PLUGINS)",
                    version="",
                )

    def _load_plugin(
        self, loader: Callable[[], object], *, name: str, distribution: str, version: str
    ) -> None:
        try:
            plugin = loader()
            self._register(plugin, name=name, distribution=distribution, version=version)
        except Exception as exc:  # a broken plugin must not take the others down
            self._infos[name] = PluginInfo(
                name=name, distribution=distribution, version=version, error=_error_line(exc)
            )

    def _register(self, plugin: object, *, name: str, distribution: str, version: str) -> None:
        with self._lock:
            if name in self._infos and self._infos[name].error is None:
                raise ValueError(f"a plugin named {name!r} is already registered")
            self._manager.register(plugin, name=name)
            try:
                self._manager.check_pending()
            except pluggy.PluginValidationError:
                self._manager.unregister(plugin)
                raise
            hooks = sorted(impl_name for impl_name in dir(plugin) if impl_name.startswith("cod_"))
            self._infos[name] = PluginInfo(
                name=name, distribution=distribution, version=version, hooks=hooks
            )
            self._detectors = self._datasets = None

    def register(self, plugin: object, *, name: str, distribution: str = "(in-process)") -> None:
        """Register a plugin object now (a module, class or instance with ``cod_*`` functions).

        Raises:
            pluggy.PluginValidationError: a ``cod_*`` function names no hook or takes wrong arguments.
        """
        self._load_once()
        self._register(plugin, name=name, distribution=distribution, version="")

    def unregister(self, name: str) -> None:
        """Remove the plugin registered under ``name``."""
        with self._lock:
            self._manager.unregister(name=name)
            self._infos.pop(name, None)
            self._detectors = self._datasets = None

    # ------------------------------------------------------------------ hook calls
    def _collect(self, hook_name: str, kind: str) -> dict[str, Any]:
        self._load_once()
        found: dict[str, Any] = {}
        caller = getattr(self._manager.hook, hook_name)
        for impl in caller.get_hookimpls():  # registration order
            info = self._infos.get(impl.plugin_name)
            distribution = info.distribution if info else impl.plugin_name

            def register(spec: Any, *, _plugin: str = distribution) -> None:
                if spec.name in found:
                    raise ValueError(
                        f"{kind} {spec.name!r} registered twice ({found[spec.name].plugin} and {_plugin})"
                    )
                object.__setattr__(spec, "plugin", _plugin)
                found[spec.name] = spec

            try:
                impl.function(register)
            except Exception as exc:
                if info is not None:
                    info.error = f"{hook_name}: {_error_line(exc)}"
        return found

    def detectors(self) -> dict[str, DetectorSpec]:
        """Every registered detector by name."""
        with self._lock:
            if self._detectors is None:
                self._detectors = self._collect("cod_register_detectors", "detector")
            return dict(self._detectors)

    def datasets(self) -> dict[str, DatasetSpec]:
        """Every registered dataset by name."""
        with self._lock:
            if self._datasets is None:
                self._datasets = self._collect("cod_register_datasets", "dataset")
            return dict(self._datasets)

    def get_detector(self, name: str) -> DetectorSpec:
        """The detector called ``name``; :class:`UnknownPluginError` lists the known ones."""
        detectors = self.detectors()
        if name not in detectors:
            raise UnknownPluginError("detector", name, list(detectors))
        return detectors[name]

    def get_dataset(self, name: str) -> DatasetSpec:
        """The dataset called ``name``; :class:`UnknownPluginError` lists the known ones."""
        datasets = self.datasets()
        if name not in datasets:
            raise UnknownPluginError("dataset", name, list(datasets))
        return datasets[name]

    def add_commands(self, cli: Any) -> None:
        """Let every plugin add its click commands to ``cli``; failures are recorded, not raised."""
        self._load_once()
        for impl in self._manager.hook.cod_register_commands.get_hookimpls():
            try:
                impl.function(cli)
            except Exception as exc:
                info = self._infos.get(impl.plugin_name)
                if info is not None:
                    info.error = f"cod_register_commands: {_error_line(exc)}"

    def plugin_infos(self) -> list[PluginInfo]:
        """Every plugin seen, loaded or failed (errors of hooks already called included)."""
        self.detectors()
        self.datasets()
        return sorted(self._infos.values(), key=lambda i: i.name)


_registry: PluginRegistry | None = None
_registry_lock = threading.Lock()


def registry() -> PluginRegistry:
    """The process-wide registry (created on first use)."""
    global _registry
    with _registry_lock:
        if _registry is None:
            _registry = PluginRegistry()
        return _registry


@contextmanager
def registered(plugin: object, *, name: str) -> Iterator[PluginRegistry]:
    """Register ``plugin`` in the process-wide registry for the duration of a ``with`` block."""
    reg = registry()
    reg.register(plugin, name=name)
    try:
        yield reg
    finally:
        reg.unregister(name)


def get_detector(name: str) -> DetectorSpec:
    """The registered detector ``name`` (see :meth:`PluginRegistry.get_detector`)."""
    return registry().get_detector(name)


def list_detectors() -> list[DetectorSpec]:
    """Every registered detector, sorted by name."""
    return [spec for _, spec in sorted(registry().detectors().items())]


def get_dataset(name: str) -> DatasetSpec:
    """The registered dataset ``name`` (see :meth:`PluginRegistry.get_dataset`)."""
    return registry().get_dataset(name)


def list_datasets() -> list[DatasetSpec]:
    """Every registered dataset, sorted by name."""
    return [spec for _, spec in sorted(registry().datasets().items())]
