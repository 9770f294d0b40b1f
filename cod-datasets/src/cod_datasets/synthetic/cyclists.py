"""Cyclists: a bicycle with luggage and its rider.

The bicycle's length (tyre to tyre) and its handlebar width make the footprint; the rider sits
inside it. So that the fitted label box, seen from any side, lies on the cyclist's pixels, the
corners of the footprint carry luggage as wide as the handlebar: rear panniers on a rack, and
at the front either low panniers on the fork or a crate on a front rack.
"""

from __future__ import annotations

import numpy as np

from cod_datasets.synthetic.parts import (
    ARM,
    BAG,
    CLOTH,
    FRAME,
    HANDLEBAR,
    LEG,
    PAINT,
    SKIN,
    TORSO,
    Part,
    box_part,
    head,
    segment,
    wheel,
)
from cod_datasets.synthetic.primitives import Material


def _bicycle(
    l: float, w: float, rng: np.random.Generator
) -> tuple[list[Part], dict[str, np.ndarray]]:
    """Wheels, frame, handlebar and luggage; returns the parts and the rider's contact points."""
    radius = min(0.35, l / 4 - 0.02)
    front, rear = l / 2 - radius, -(l / 2 - radius)  # hub x
    hub_z = radius
    colour = PAINT[rng.integers(len(PAINT))]
    parts = [
        wheel(x, 0.0, hub_z, radius, 0.025, radius - 0.05, (0.06, 0.06, 0.06), 0.1)
        for x in (front, rear)
    ]
    bracket = np.array([rear + 0.43, 0.0, hub_z - 0.05])
    seat = np.array([bracket[0] - 0.17, 0.0, hub_z + 0.6])
    head_tube = np.array([front - 0.2, 0.0, hub_z + 0.5])
    for p0, p1 in (
        (bracket, seat),
        (bracket, head_tube),
        (seat, head_tube),
        (np.array([rear, 0.0, hub_z]), bracket),
        (np.array([rear, 0.0, hub_z]), seat),
        (np.array([front, 0.0, hub_z]), head_tube),
    ):
        parts.append(segment(p0, p1, 0.022, 0.022, Material.METAL, colour, 0.4, FRAME))
    bar = np.array([front - 0.12, 0.0, hub_z + 0.66])
    parts.append(segment(head_tube, bar, 0.02, 0.02, Material.METAL, (0.1, 0.1, 0.1), 0.35, FRAME))
    parts.append(
        box_part(bar, (0.025, w / 2, 0.025), Material.METAL, (0.1, 0.1, 0.1), 0.35, HANDLEBAR)
    )
    luggage = CLOTH[rng.integers(len(CLOTH))] * 0.9
    # Rear rack and panniers, from behind the rear hub to the seat tube.
    parts.append(
        box_part(
            (rear - 0.04, 0.0, hub_z + 0.36),
            (0.25, 0.08, 0.015),
            Material.METAL,
            (0.15, 0.15, 0.15),
            0.35,
            FRAME,
        )
    )
    for side in (1.0, -1.0):
        parts.append(
            box_part(
                (rear - 0.06, side * (w / 2 - 0.01 - 0.07), hub_z + 0.15),
                (0.23, 0.07, 0.2),
                Material.CLOTH,
                luggage,
                0.3,
                BAG,
            )
        )
    if rng.random() < 0.6:  # low panniers on the fork
        for side in (1.0, -1.0):
            parts.append(
                box_part(
                    (front + 0.06, side * (w / 2 - 0.015 - 0.065), hub_z + 0.05),
                    (0.17, 0.065, 0.16),
                    Material.CLOTH,
                    luggage,
                    0.3,
                    BAG,
                )
            )
    else:  # a crate on a front rack above the wheel
        crate = CLOTH[rng.integers(len(CLOTH))] * 0.8
        parts.append(
            box_part(
                (front + 0.08, 0.0, hub_z + 0.48),
                (0.2, w / 2 - 0.02, 0.13),
                Material.CLOTH,
                crate,
                0.3,
                BAG,
            )
        )
    return parts, {"bracket": bracket, "seat": seat, "bar": bar}


def cyclist_parts(size: np.ndarray, rng: np.random.Generator) -> list[Part]:
    """Bicycle and rider leaning forward to the handlebar, footprint ``size = (l, w, h)``."""
    l, w, h = (float(v) for v in size)
    parts, at = _bicycle(l, w, rng)
    top = CLOTH[rng.integers(len(CLOTH))]
    trousers = CLOTH[rng.integers(len(CLOTH))] * 0.8
    skin = SKIN[rng.integers(len(SKIN))]
    head_r = 0.105
    hip = at["seat"] + np.array([0.0, 0.0, 0.08])
    shoulder = np.array([hip[0] + 0.3, 0.0, h - 2 * head_r - 0.06])
    torso_half_w = min(0.19, w / 2 - 0.07)
    parts.append(segment(hip, shoulder, 0.12, torso_half_w, Material.CLOTH, top, 0.25, TORSO))
    crank = float(rng.uniform(0, 2 * np.pi))
    for side, phase in ((1, 0.0), (-1, np.pi)):
        pedal = at["bracket"] + np.array(
            [0.17 * np.cos(crank + phase), 0.0, 0.17 * np.sin(crank + phase)]
        )
        knee = (hip + pedal) / 2 + np.array([0.22, side * 0.04, 0.08])
        y = np.array([0.0, side * 0.12, 0.0])
        for a, b in ((hip, knee), (knee, pedal)):
            parts.append(segment(a + y, b + y, 0.06, 0.06, Material.CLOTH, trousers, 0.2, LEG))
    for side in (1, -1):
        y = side * min(0.2, w / 2 - 0.05)
        hand = at["bar"] + np.array([0.0, y, 0.04])
        start = shoulder + np.array([0.0, side * (torso_half_w - 0.02), 0.0])
        parts.append(segment(start, hand, 0.04, 0.04, Material.CLOTH, top, 0.25, ARM))
    parts.append(head(shoulder + np.array([0.06, 0.0, head_r + 0.05]), head_r, skin))
    return parts
