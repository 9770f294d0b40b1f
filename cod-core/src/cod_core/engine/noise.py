"""Calibration-noise settings of a run: ``none``, the presets, or ``rot=RAD,trans=M``.

``paper`` is the paper's setting: a rotation standard deviation of 0.01 rad about each camera
axis and a translation standard deviation of 0.045 m along each axis; ``rot`` and ``trans``
keep only its rotation or only its translation. Draws are seeded per frame
(:class:`~cod_core.geometry.CalibrationNoise`), so a run is reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from cod_core.errors import CodInputError
from cod_core.geometry import CalibrationNoise

__all__ = ["NOISE_PRESETS", "parse_calibration_noise"]

#: preset name -> (rotation std per axis in radians, translation std per axis in metres)
NOISE_PRESETS: dict[str, tuple[float, float]] = {
    "none": (0.0, 0.0),
    "paper": (0.01, 0.045),
    "rot": (0.01, 0.0),
    "trans": (0.0, 0.045),
}


def _std(text: str, key: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise CodInputError(
            f"calibration noise {spec!r}: {key} is not a number: {text!r}"
        ) from None
    if not math.isfinite(value) or value < 0:
        raise CodInputError(f"calibration noise {spec!r}: {key} must be finite and >= 0")
    return value


def parse_calibration_noise(
    spec: str | Mapping[str, Any] | CalibrationNoise | None, *, seed: int = 0
) -> CalibrationNoise | None:
    """The :class:`CalibrationNoise` of ``spec`` (None for no noise).

    ``spec``: None or ``"none"``; a preset (``paper``, ``rot``, ``trans``); ``"rot=RAD,trans=M"``
    (either part may be left out; the same std on every axis); a dict with ``rotation_std`` and
    ``translation_std`` (a number or three); or a ``CalibrationNoise``.
    """
    if spec is None:
        return None
    if isinstance(spec, CalibrationNoise):
        return None if spec.is_zero else spec
    if isinstance(spec, Mapping):
        unknown = set(spec) - {"rotation_std", "translation_std", "seed"}
        if unknown:
            raise CodInputError(f"calibration noise: unknown keys {sorted(unknown)}")

        def axes(v: Any) -> tuple[float, float, float]:
            return tuple(v) if isinstance(v, list | tuple) else (float(v),) * 3

        noise = CalibrationNoise(
            rotation_std=axes(spec.get("rotation_std", 0.0)),
            translation_std=axes(spec.get("translation_std", 0.0)),
            seed=int(spec.get("seed", seed)),
        )
        return None if noise.is_zero else noise
    text = str(spec).strip()
    if text in NOISE_PRESETS:
        rot, trans = NOISE_PRESETS[text]
    else:
        rot = trans = 0.0
        for part in filter(None, (p.strip() for p in text.split(","))):
            key, sep, value = part.partition("=")
            if not sep or key.strip() not in ("rot", "trans"):
                raise CodInputError(
                    f"calibration noise {text!r}: expected a preset "
                    f"({', '.join(NOISE_PRESETS)}) or rot=RAD,trans=M"
                )
            if key.strip() == "rot":
                rot = _std(value, "rot", text)
            else:
                trans = _std(value, "trans", text)
    noise = CalibrationNoise(rotation_std=(rot,) * 3, translation_std=(trans,) * 3, seed=seed)
    return None if noise.is_zero else noise
