"""Run configs as data: TOML files with ``base = ...`` inheritance and ``a.b=v`` overrides.

The built-in ``tiny`` config (``configs/tiny.toml``) holds every key a run config may set; a
key it does not hold is an error (:class:`ConfigError`), except inside the open tables
``model.overrides`` (preset keys of the model builder) and ``data.options`` (dataset builder
options). A config file states only what differs from its base::

    base = "tiny"            # a built-in name, or a path relative to this file
    [optimization]
    lr = 2e-4

:func:`load_run_config` returns the resolved config (a plain, JSON-serializable dict without
``base``); :func:`dump_toml` writes it back as TOML, :func:`override_text` an override that sets
a value as it is (a path with quotes or backslashes too).
"""

from __future__ import annotations

import copy
import datetime as dt
import difflib
import math
import os
import string
import tomllib
from collections.abc import Mapping, Sequence
from importlib.resources import files
from pathlib import Path
from typing import Any

from cod_core.errors import CodInputError

__all__ = [
    "BUILTIN_CONFIGS",
    "CHOICES",
    "OPEN_TABLES",
    "ConfigError",
    "apply_override",
    "dump_toml",
    "load_run_config",
    "override_text",
]

BUILTIN_CONFIGS = ("tiny", "kitti")
#: tables whose keys are free (passed on to a builder)
OPEN_TABLES = ("model.overrides", "data.options")
#: keys whose value must be one of a few words
CHOICES: dict[str, tuple[str, ...]] = {
    "model.kind": ("cod", "lidar", "image"),
    "data.train_crop": ("given", "noisy"),
    "optimization.schedule": ("onecycle", "cosine", "constant"),
    "runtime.device": ("auto", "cpu", "cuda"),
}
_MAX_BASE_DEPTH = 16
_TYPE_WORDS = {bool: "true or false", int: "an integer", float: "a number", str: "a string",
               list: "a list"}  # fmt: skip


class ConfigError(CodInputError):
    """A run config that cannot be used: unknown key, wrong type, bad value, missing base."""


def _builtin_text(name: str) -> str:
    return files("cod_core.engine").joinpath("configs", f"{name}.toml").read_text("utf-8")


def _parse(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"not valid TOML: {err}", path=source) from None


def _read_layers(
    base_or_path: str | Path, *, relative_to: Path | None, chain: tuple[tuple[str, str], ...]
) -> list[tuple[str, dict]]:
    """The config and its bases as ``(source, table)``, root first; ``chain``: the
    ``(identity, source)`` of the files that named this one as their base, first file first."""
    name = str(base_or_path)
    if name in BUILTIN_CONFIGS:
        layer, source, here = _parse(_builtin_text(name), f"<built-in {name}>"), name, None
        identity = f"<built-in {name}>"
    else:
        path = Path(name)
        if relative_to is not None and not path.is_absolute():
            path = relative_to / path
        if not path.is_file():
            what = "no such config file" if not path.exists() else "not a regular file"
            raise ConfigError(f"{what} (built-in configs: {', '.join(BUILTIN_CONFIGS)})", path=path)
        source, identity, here = str(path), str(path.resolve()), path.parent
        if identity in (known for known, _ in chain):
            top = Path(chain[0][1]).parent  # the chain named from the first file's folder
            cycle = " -> ".join(os.path.relpath(s, top) for s in [*(s for _, s in chain), source])
            raise ConfigError(f"its bases form a cycle: {cycle}", path=chain[0][1])
        if len(chain) >= _MAX_BASE_DEPTH:
            raise ConfigError(f"more than {_MAX_BASE_DEPTH} nested bases (the next: {source})",
                              path=chain[0][1])  # fmt: skip
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise ConfigError(f"cannot read: {err}", path=path) from None
        layer = _parse(text, source)
    base = layer.pop("base", None)
    if base is None:
        if name != "tiny":  # every chain ends in the root config that defines the keys
            base = "tiny"
        else:
            return [(source, layer)]
    if not isinstance(base, str):
        raise ConfigError("'base' must be a string (a built-in name or a path)", path=source)
    below = _read_layers(base, relative_to=here, chain=(*chain, (identity, source)))
    return [*below, (source, layer)]


def _is_open(dotted: str) -> bool:
    return any(dotted == t or dotted.startswith(t + ".") for t in OPEN_TABLES)


def _check_type(dotted: str, value: Any, default: Any, source: str) -> Any:
    """``value`` checked against the type of the root config's ``default``."""
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, list):
        ok = isinstance(value, list)
    else:
        ok = isinstance(value, type(default))
    if not ok:
        kind = _TYPE_WORDS.get(type(default), type(default).__name__)
        raise ConfigError(f"{dotted} must be {kind}, got {value!r}", path=source)
    if dotted in CHOICES and value not in CHOICES[dotted]:
        raise ConfigError(
            f"{dotted} must be one of {', '.join(CHOICES[dotted])}, got {value!r}", path=source
        )
    return value


def _unknown_key(dotted: str, key: str, root: Mapping, prefix: str) -> str:
    """The message of an unknown key, with the known key it is closest to, if any."""
    close = difflib.get_close_matches(key, list(root), n=1)
    if not close and not prefix:  # a key of a table given at the top: `--set lr=1e-3`
        close = [f"{t}.{key}" for t, v in root.items() if isinstance(v, Mapping) and key in v]
    hint = f"did you mean {prefix + close[0]!r}? " if close else ""
    return f"unknown key {dotted!r} ({hint}known here: {', '.join(sorted(root))})"


def _check_plain(dotted: str, value: Any, source: str) -> None:
    """Refuse what TOML holds but a run config (JSON in checkpoints) does not: dates, times."""
    if isinstance(value, dt.date | dt.time):
        raise ConfigError(f"{dotted} is a TOML date or time ({value}); a run config holds "
                          "strings, numbers, booleans, lists and tables (quote it)",
                          path=source)  # fmt: skip
    if isinstance(value, list):
        for index, item in enumerate(value):
            _check_plain(f"{dotted}[{index}]", item, source)
    elif isinstance(value, dict):
        for key, item in value.items():
            _check_plain(f"{dotted}.{key}", item, source)


def _merge(into: dict, layer: Mapping, *, root: Mapping | None, prefix: str, source: str) -> None:
    """Merge ``layer`` into ``into``; keys must exist in ``root`` (None inside open tables)."""
    for key, value in layer.items():
        dotted = f"{prefix}{key}"
        if root is not None and key not in root:
            raise ConfigError(_unknown_key(dotted, key, root, prefix), path=source)
        default = None if root is None else root[key]
        if isinstance(default, dict) or (root is None and isinstance(value, dict)):
            if not isinstance(value, dict):
                raise ConfigError(f"{dotted} must be a table", path=source)
            child_root = None if _is_open(dotted) or root is None else default
            _merge(into.setdefault(key, {}), value, root=child_root, prefix=dotted + ".",
                   source=source)  # fmt: skip
        elif root is None:
            _check_plain(dotted, value, source)
            into[key] = value
        else:
            _check_plain(dotted, value, source)
            into[key] = _check_type(dotted, value, default, source)


def _parse_override_value(key: str, text: str) -> Any:
    """A TOML value (``2e-4``, ``true``, ``["Car"]``, ``"x"``), else the text as a string; text
    that starts as a TOML string, list or table must be one."""
    try:
        parsed = tomllib.loads(f"v = {text}")
        if list(parsed) == ["v"]:  # not `1\nseed = 2`: the text after a newline is the value's
            return parsed["v"]
    except tomllib.TOMLDecodeError as err:
        if text[:1] in ("'", '"', "[", "{"):
            why = str(err).split(" (at line")[0]
            raise ConfigError(f"--set {key}: {text!r} is not a valid TOML value ({why}); write a "
                              "string as \"...\" with \\ and \" escaped") from None  # fmt: skip
    return text


def apply_override(config: dict, root: Mapping, override: str) -> None:
    """Apply one ``a.b.c=value`` override in place (checked against ``root``)."""
    key, sep, raw = override.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"override {override!r} is not of the form key=value")
    parts = key.split(".")
    layer: dict[str, Any] = {}
    node = layer
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = _parse_override_value(key, raw.strip())
    _merge(config, layer, root=root, prefix="", source=f"--set {key}")


def load_run_config(base_or_path: str | Path = "tiny", *, overrides: Sequence[str] = ()) -> dict:
    """The resolved run config of a built-in name (``tiny``, ``kitti``) or a TOML file, with
    ``overrides`` (``"optimization.lr=2e-4"``) applied last.

    Raises:
        ConfigError: unknown key, wrong type or value, unreadable file, missing base.
    """
    root = _parse(_builtin_text("tiny"), "<built-in tiny>")
    root.pop("base", None)
    config = copy.deepcopy(root)
    layers = _read_layers(base_or_path, relative_to=None, chain=())
    for source, layer in layers[1:]:
        _merge(config, layer, root=root, prefix="", source=source)
    for override in overrides:
        apply_override(config, root, override)
    _check_ranges(config)
    if config["data"]["root"]:
        # against the current folder, once: the checkpoint that stores this config names the
        # same folder wherever `cod predict` reads it later
        config["data"]["root"] = os.path.abspath(os.path.expanduser(config["data"]["root"]))
    return config


def _check_ranges(config: Mapping) -> None:
    if not 0 <= config["seed"] < 2**32:  # numpy's seeds; FrameOrder's seed * 1_000_003 fits 64 bits
        raise ConfigError(f"seed must be in [0, 2**32 - 1 = {2**32 - 1}], got {config['seed']}")
    opt = config["optimization"]
    for key in ("epochs", "max_steps", "warmup_steps"):
        if opt[key] < 0:
            raise ConfigError(f"optimization.{key} must be >= 0, got {opt[key]}")
    if opt["epochs"] == 0 and opt["max_steps"] == 0:
        raise ConfigError("optimization.epochs or optimization.max_steps must be > 0")
    if opt["batch_size"] < 1:
        raise ConfigError(f"optimization.batch_size must be >= 1, got {opt['batch_size']}")
    for key in ("lr", "weight_decay", "backbone_lr_mult", "grad_clip"):
        if not math.isfinite(opt[key]) or opt[key] < 0:
            raise ConfigError(f"optimization.{key} must be a finite number >= 0, got {opt[key]}")
    for key in ("warmup_start_factor", "min_lr_factor"):  # factors of lr; NaN fails too
        if not 0.0 <= opt[key] <= 1.0:
            raise ConfigError(f"optimization.{key} must be in [0, 1], got {opt[key]}")
    if not 0.0 <= opt["ema_decay"] < 1.0:
        raise ConfigError(f"optimization.ema_decay must be in [0, 1), got {opt['ema_decay']}")
    names = list(config["model"]["class_names"])
    if not names:
        raise ConfigError("model.class_names must name at least one class")
    if any(not isinstance(n, str) or not n.strip() for n in names):
        raise ConfigError(f"model.class_names must be non-empty names, got {names}")
    folded = [n.casefold() for n in names]  # cod-eval compares classes without case
    twice = sorted({n for n, f in zip(names, folded) if folded.count(f) > 1})
    if twice:
        raise ConfigError(f"model.class_names names {', '.join(twice)} more than once: {names}")
    if config["runtime"]["find_unused_parameters"] not in ("auto", "on", "off"):
        raise ConfigError("runtime.find_unused_parameters must be auto, on or off, got "
                          f"{config['runtime']['find_unused_parameters']!r}")  # fmt: skip
    runtime = config["runtime"]
    for key in ("devices", "threads", "log_every", "checkpoint_every_epochs"):
        if runtime[key] < 1:
            raise ConfigError(f"runtime.{key} must be >= 1, got {runtime[key]}")
    if runtime["num_workers"] < 0:
        raise ConfigError(f"runtime.num_workers must be >= 0, got {runtime['num_workers']}")


# ---------------------------------------------------------------------------- TOML output
_BARE = frozenset(string.ascii_letters + string.digits + "-_")
_ESCAPES = {"\\": "\\\\", '"': '\\"', "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f",
            "\r": "\\r"}  # fmt: skip


def _toml_key(key: str) -> str:
    return key if key and set(key) <= _BARE else _toml_value(key)


def _toml_string(value: str) -> str:
    """A TOML basic string: every control character escaped (TOML allows none raw but tab)."""
    out = (_ESCAPES.get(c) or (f"\\u{ord(c):04x}" if c < " " or c == "\x7f" else c) for c in value)
    return '"' + "".join(out) + '"'


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):  # in a list: an inline table
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
    if value is None:
        raise ValueError("TOML has no null; leave the key out")
    raise ValueError(f"cannot write {type(value).__name__} as TOML")


def override_text(key: str, value: Any) -> str:
    """The override ``key=value`` that sets ``key`` to ``value`` as it is (a string quoted and
    escaped as TOML, whatever quotes, backslashes or spaces it holds)."""
    return f"{key}={_toml_value(value)}"


def dump_toml(config: Mapping[str, Any]) -> str:
    """``config`` (nested dicts of str, bool, int, float and lists) as TOML text."""
    lines: list[str] = []

    def table(node: Mapping[str, Any], path: list[str]) -> None:
        scalars = {k: v for k, v in node.items() if not isinstance(v, Mapping) and v is not None}
        tables = {k: v for k, v in node.items() if isinstance(v, Mapping)}
        if path:
            lines.append("")
            lines.append("[" + ".".join(_toml_key(p) for p in path) + "]")
        lines.extend(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in scalars.items())
        for key, child in tables.items():
            table(child, [*path, key])

    table(config, [])
    return "\n".join(lines).lstrip("\n") + "\n"
