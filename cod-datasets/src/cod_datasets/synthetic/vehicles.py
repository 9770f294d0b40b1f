"""Cars, vans, trucks and buses: a painted body, a glass cabin and four wheels."""

from __future__ import annotations

import numpy as np

from cod_datasets.synthetic.parts import (
    BODY,
    CABIN,
    PAINT,
    PAINT_WEIGHTS,
    Part,
    box_part,
    wheel,
)
from cod_datasets.synthetic.primitives import Material


def car_parts(size: np.ndarray, rng: np.random.Generator, *, van: bool = False) -> list[Part]:
    """Body, cabin (glass) and four wheels filling a car (or van) box of ``size`` (l, w, h).

    The body spans the whole footprint, so the label box fitted around the parts keeps the
    sampled length and width.
    """
    l, w, h = size
    paint = PAINT[rng.choice(len(PAINT), p=PAINT_WEIGHTS)] * rng.uniform(0.9, 1.05)
    paint = np.clip(paint, 0, 1)
    refl = float(0.12 + 0.35 * paint.mean() + rng.uniform(-0.04, 0.04))
    radius = min(0.2 * h + 0.02, 0.36) if not van else 0.34
    clearance = 0.04  # sills and bumpers reach down close to the road
    bottom = -h / 2
    body_top = bottom + (0.55 if not van else 0.5) * h
    parts = [
        box_part(
            (0.0, 0.0, (bottom + clearance + body_top) / 2),
            (l / 2, w / 2, (body_top - bottom - clearance) / 2),
            Material.CAR_BODY,
            paint,
            refl,
            BODY,
        )
    ]
    cabin_len = (rng.uniform(0.46, 0.56) if not van else rng.uniform(0.72, 0.8)) * l
    cabin_x = -0.06 * l if not van else -(l - cabin_len) / 2 + 0.02
    cabin_half_w = w / 2 - rng.uniform(0.06, 0.1)
    parts.append(
        box_part(
            (cabin_x, 0.0, (body_top + h / 2) / 2),
            (cabin_len / 2, cabin_half_w, (h / 2 - body_top) / 2),
            Material.CAR_GLASS,
            paint,
            refl,
            CABIN,
        )
    )
    wheel_x = 0.5 * l - max(0.15 * l, radius + 0.08)
    half_width = 0.11
    wheel_y = w / 2 - half_width - 0.01
    for sx in (1, -1):
        for sy in (1, -1):
            parts.append(
                wheel(
                    sx * wheel_x,
                    sy * wheel_y,
                    bottom + radius,
                    radius,
                    half_width,
                    0.0,
                    (0.05, 0.05, 0.05),
                    0.06,
                )
            )
    return parts
