"""The plugin manager: loads ``cod`` entry points lazily and once, and keeps the registries.

- Entry points of the group ``cod`` are imported on the first query, not at import time.
- A plugin that fails to import, or whose hook raises (any exception, ``SystemExit`` included;
  only ``KeyboardInterrupt`` goes through), is recorded with its error (``cod plugins`` shows it)
  and the other plugins keep working. A hook that raises contributes nothing.
- Registration collects every plugin's specs (and commands) first, then resolves names in a
  stable order: the built-in distributions (:data:`BUILTIN_DISTRIBUTIONS`), then third-party
  entry points by distribution name, then ``COD_PLUGINS`` modules, then in-process plugins in
  registration order. A name (or command) taken by an earlier plugin is refused and recorded
  against the later one; the earlier one keeps everything it registered.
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
from typing import TYPE_CHECKING, Any

import pluggy

from cod_core.errors import UnknownPluginError
from cod_core.plugins import hookspecs
from cod_core.plugins.commands import CommandCollector, apply_additions
from cod_core.plugins.specs import DatasetSpec, DetectorSpec

if TYPE_CHECKING:
    import click

PROJECT = "cod"
ENTRY_POINT_GROUP = "cod"
hookimpl = pluggy.HookimplMarker(PROJECT)
#: COD's own distributions: their plugins are resolved first, so no third party can shadow them.
BUILTIN_DISTRIBUTIONS = ("cod-core", "cod-eval", "cod-datasets", "cod-detectors")


@dataclass(kw_only=True)
class PluginInfo:
    """One plugin as ``cod plugins`` lists it."""

    name: str
    distribution: str
    version: str
    hooks: list[str] = field(default_factory=list)
    error: str | None = None
    #: the error of each hook call that failed or had a registration refused (``error`` joins them)
    hook_errors: dict[str, str] = field(default_factory=dict, repr=False, compare=False)

    def record_hook_errors(self, hook: str, messages: list[str]) -> None:
        """Replace ``hook``'s recorded errors with ``messages`` (none: the hook went well)."""
        if messages:
            self.hook_errors[hook] = f"{hook}: " + "; ".join(messages)
        else:
            self.hook_errors.pop(hook, None)
        self.error = "; ".join(self.hook_errors[h] for h in sorted(self.hook_errors)) or None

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


#: Exceptions a plugin may raise that still stop the program (Ctrl-C); everything else is recorded.
_NOT_RECORDED = (KeyboardInterrupt,)


class PluginRegistry:
    """Plugins and what they registered. Use the module functions for the process-wide instance."""

    def __init__(self, *, autoload: bool | None = None) -> None:
        if autoload is None:
            autoload = not os.environ.get("COD_DISABLE_PLUGIN_AUTOLOAD")
        self._autoload = autoload
        self._manager = CodPluginManager()
        self._infos: dict[str, PluginInfo] = {}
        #: resolution order of each registered plugin (see the module docstring)
        self._rank: dict[str, tuple[int, str, int]] = {}
        self._registrations = 0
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
                for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=_entry_point_order):
                    dist = ep.dist.name if ep.dist is not None else "(unknown)"
                    version = ep.dist.version if ep.dist is not None else ""
                    group = 0 if dist in BUILTIN_DISTRIBUTIONS else 1
                    self._load_plugin(
                        lambda ep=ep: ep.load(),
                        name=ep.name,
                        distribution=dist,
                        version=version,
                        rank=(group, dist, self._registrations),
                    )
            for module in filter(
                None, (m.strip() for m in os.environ.get("COD_PLUGINS", "").split(","))
            ):
                self._load_plugin(
                    lambda m=module: importlib.import_module(m),
                    name=module,
                    distribution="(COD_PLUGINS)",
                    version="",
                    rank=(2, "", self._registrations),
                )

    def _load_plugin(
        self,
        loader: Callable[[], object],
        *,
        name: str,
        distribution: str,
        version: str,
        rank: tuple[int, str, int],
    ) -> None:
        try:
            plugin = loader()
            self._register(plugin, name=name, distribution=distribution, version=version, rank=rank)
        except _NOT_RECORDED:
            raise
        except BaseException as exc:  # SystemExit too: one broken plugin must not stop the rest
            key = name
            if name in self._infos and self._infos[name].error is None:
                key = f"{name} ({distribution})"  # keep the plugin that holds the name listed
            self._infos[key] = PluginInfo(
                name=name, distribution=distribution, version=version, error=_error_line(exc)
            )

    def _register(
        self,
        plugin: object,
        *,
        name: str,
        distribution: str,
        version: str,
        rank: tuple[int, str, int],
    ) -> None:
        with self._lock:
            if name in self._infos and self._infos[name].error is None:
                holder = self._infos[name].distribution
                raise ValueError(f"a plugin named {name!r} is already registered (by {holder})")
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
            self._rank[name] = rank
            self._registrations += 1
            self._detectors = self._datasets = None

    def register(self, plugin: object, *, name: str, distribution: str = "(in-process)") -> None:
        """Register a plugin object now (a module, class or instance with ``cod_*`` functions).

        In-process plugins are resolved after every loaded one, in the order registered.

        Raises:
            pluggy.PluginValidationError: a ``cod_*`` function names no hook or takes wrong arguments.
            ValueError: a plugin called ``name`` is registered already.
        """
        self._load_once()
        with self._lock:
            rank = (3, "", self._registrations)
            self._register(plugin, name=name, distribution=distribution, version="", rank=rank)

    def unregister(self, name: str) -> None:
        """Remove the plugin registered under ``name``."""
        with self._lock:
            self._manager.unregister(name=name)
            self._infos.pop(name, None)
            self._rank.pop(name, None)
            self._detectors = self._datasets = None

    # ------------------------------------------------------------------ hook calls
    def _ordered_impls(self, hook_name: str) -> list[pluggy.HookImpl]:
        """``hook_name``'s implementations in resolution order (built-ins first)."""
        impls = getattr(self._manager.hook, hook_name).get_hookimpls()
        return sorted(impls, key=lambda impl: self._rank.get(impl.plugin_name, (4, "", 0)))

    def _collect(self, hook_name: str, kind: str, spec_type: type) -> dict[str, Any]:
        """Call every plugin's ``hook_name``, then keep the first spec of each name.

        A plugin's hook that raises contributes nothing; a spec whose name an earlier plugin
        took (or that is not a ``spec_type``) is left out and recorded against its plugin.
        """
        self._load_once()
        collected: list[tuple[pluggy.HookImpl, list[Any], list[str]]] = []
        for impl in self._ordered_impls(hook_name):
            specs: list[Any] = []
            try:
                impl.function(specs.append)
            except _NOT_RECORDED:
                raise
            except BaseException as exc:
                collected.append((impl, [], [_error_line(exc)]))
            else:
                collected.append((impl, specs, []))
        found: dict[str, Any] = {}
        for impl, specs, errors in collected:
            info = self._infos.get(impl.plugin_name)
            distribution = info.distribution if info else impl.plugin_name
            for spec in specs:
                if not isinstance(spec, spec_type):
                    errors.append(f"registered a {type(spec).__name__}, not a {spec_type.__name__}")
                elif spec.name in found:
                    errors.append(
                        f"{kind} {spec.name!r} registered twice: {found[spec.name].plugin}'s"
                        " (earlier in plugin order) is kept, this one is left out"
                    )
                else:
                    object.__setattr__(spec, "plugin", distribution)
                    found[spec.name] = spec
            if info is not None:
                info.record_hook_errors(hook_name, errors)
        return found

    def detectors(self) -> dict[str, DetectorSpec]:
        """Every registered detector by name."""
        with self._lock:
            if self._detectors is None:
                self._detectors = self._collect("cod_register_detectors", "detector", DetectorSpec)
            return dict(self._detectors)

    def datasets(self) -> dict[str, DatasetSpec]:
        """Every registered dataset by name."""
        with self._lock:
            if self._datasets is None:
                self._datasets = self._collect("cod_register_datasets", "dataset", DatasetSpec)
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

    def add_commands(self, cli: click.Group) -> None:
        """Let every plugin add its click commands to ``cli``, in resolution order.

        Each hook gets a :class:`~cod_core.plugins.commands.CommandCollector`; its additions are
        applied after it returns, except those whose command exists already (a core command or
        one of an earlier plugin), which are recorded against the plugin. Nothing is raised.
        """
        self._load_once()
        for impl in self._ordered_impls("cod_register_commands"):
            collector = CommandCollector(target=cli, path=(), additions=[])
            try:
                impl.function(collector)
            except _NOT_RECORDED:
                raise
            except BaseException as exc:
                errors = [_error_line(exc)]
            else:
                errors = apply_additions(cli, collector.requested())
            info = self._infos.get(impl.plugin_name)
            if info is not None:
                info.record_hook_errors("cod_register_commands", errors)

    def plugin_infos(self) -> list[PluginInfo]:
        """Every plugin seen, loaded or failed (errors of hooks already called included)."""
        self.detectors()
        self.datasets()
        return sorted(self._infos.values(), key=lambda i: (i.name, i.distribution))


def _entry_point_order(ep: Any) -> tuple[int, str, str]:
    """Built-in distributions first, then third-party ones by distribution name."""
    dist = ep.dist.name if ep.dist is not None else "(unknown)"
    return (0 if dist in BUILTIN_DISTRIBUTIONS else 1, dist, ep.name)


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
