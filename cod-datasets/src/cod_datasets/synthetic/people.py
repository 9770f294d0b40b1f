"""Pedestrians: a walking person whose stride, arm swing and bags reach the extent of its box.

The label box is fitted around the parts (``objects.fit_label``), so the person must fill its
footprint for the box, seen from any side, to lie on the person's pixels: the stride (shoes
included) spans the sampled length, the arms, slightly away from the body, span the sampled
width, and each arm swings against its leg so every corner of the footprint has a foot or a
hand near it — the forward leg's side also gets its foot turned out, as people walk.
"""

from __future__ import annotations

import numpy as np

from cod_datasets.synthetic.parts import (
    ARM,
    BAG,
    CLOTH,
    LEG,
    SHOE,
    SHOES,
    SKIN,
    TORSO,
    Part,
    box_part,
    head,
    segment,
)
from cod_datasets.synthetic.primitives import Material, rotation_z

_ANGLES = np.deg2rad(np.linspace(0.0, 55.0, 111))


def _swing(target: float, upper: float, fore: float, flex: float) -> float:
    """Upper-arm angle (from vertical, radians) whose hand reaches ``target`` along x when the
    elbow is bent by ``flex`` (``target`` < 0: swinging back, the forearm still bent forward)."""
    reach = upper * np.sin(_ANGLES) + fore * np.sin(_ANGLES + np.sign(target) * flex)
    return float(_ANGLES[np.argmin(np.abs(reach - abs(target)))]) * float(np.sign(target))


def _arm(shoulder, angle, flex, upper, fore, out, half, colour, skin) -> list[Part]:
    """Upper arm, forearm and hand; ``angle`` > 0 swings forward, ``out`` moves the hand sideways."""
    elbow = shoulder + np.array([upper * np.sin(angle), out / 2, -upper * np.cos(angle)])
    bend = angle + flex  # the elbow always bends the forearm forward
    hand = elbow + np.array([fore * np.sin(bend), out / 2, -fore * np.cos(bend)])
    wrist = elbow + 0.8 * (hand - elbow)
    return [
        segment(shoulder, elbow, half, half, Material.CLOTH, colour, 0.25, ARM),
        segment(elbow, wrist, half * 0.9, half * 0.9, Material.CLOTH, colour, 0.25, ARM),
        segment(wrist, hand, half * 0.8, half * 0.6, Material.SKIN, skin, 0.3, ARM),
    ]


def pedestrian_parts(size: np.ndarray, rng: np.random.Generator) -> list[Part]:
    """A person walking along +x with the footprint ``size = (l, w, h)`` (feet on z = 0).

    Left or right leg forward at random; 0–2 bags (backpack, shoulder bag on the forward leg's
    side). Proportions scale with the height; the stride comes from the length.
    """
    l, w, h = (float(v) for v in size)
    s = h / 1.73
    w = min(w, 0.66 * s)  # wider than that, arms and feet could no longer fill the box
    lead = 1.0 if rng.random() < 0.5 else -1.0  # +1: the left leg is forward
    top = CLOTH[rng.integers(len(CLOTH))]
    trousers = CLOTH[rng.integers(len(CLOTH))] * 0.8
    skin = SKIN[rng.integers(len(SKIN))]
    shoes = SHOES[rng.integers(len(SHOES))]
    # Feet: shoes 0.26 m long (toe 0.17 ahead of the ankle), turned out by 6–12°.
    shoe_half = np.array([0.13, 0.05, 0.045]) * s
    toe, heel = 0.17 * s, 0.09 * s
    ankle_z = 0.08 * s
    stride = float(np.clip((l - toe - heel) / 2, 0.06, 0.34))  # ankle offset from the hip
    arm_half = 0.045 * s
    torso_half_w = float(np.clip(w / 2 - 0.13 * s, 0.13 * s, 0.2 * s))
    shoulder_y = torso_half_w + arm_half + 0.005
    hand_out = max(w / 2 - shoulder_y - arm_half, 0.0)  # arms held out to the width
    # Feet a little apart, their outer edges near the arms' line (see the module docstring).
    foot_y = float(np.clip(w / 2 - 0.03 * s - shoe_half[1], 0.1 * s, 0.24 * s))
    hip_y = 0.12 * s
    leg_len = 0.46 * h
    hip_z = ankle_z + np.sqrt(max(leg_len**2 - stride**2 - (foot_y - hip_y) ** 2, 0.25))
    parts: list[Part] = []
    for side in (1.0, -1.0):
        ax = stride if side == lead else -stride
        ankle = np.array([ax, side * foot_y, ankle_z])
        hip = np.array([0.0, side * hip_y, hip_z])
        parts.append(segment(hip, ankle, 0.075 * s, 0.075 * s, Material.CLOTH, trousers, 0.2, LEG))
        turn = side * np.deg2rad(rng.uniform(6.0, 12.0)) if side == lead else 0.0
        centre = ankle + rotation_z(turn) @ np.array([(toe - heel) / 2, 0.0, 0.0])
        centre[2] = shoe_half[2]
        parts.append(
            box_part(centre, shoe_half, Material.CLOTH, shoes, 0.15, SHOE, rotation_z(turn))
        )
    head_r = 0.115 * s
    shoulder_z = h - 2 * head_r - 0.05 * s
    parts.append(
        box_part(
            (0.0, 0.0, (hip_z - 0.05 + shoulder_z) / 2),
            (0.12 * s, torso_half_w, (shoulder_z - hip_z + 0.05) / 2 + 0.03),
            Material.CLOTH,
            top,
            0.25,
            TORSO,
        )
    )
    upper, fore = 0.18 * h, 0.19 * h
    for side in (1.0, -1.0):
        forward = side != lead  # each arm swings against its leg
        target = stride + toe - 0.05 * s if forward else -(stride + heel - 0.04 * s)
        flex = np.deg2rad(rng.uniform(30.0, 45.0) if forward else rng.uniform(10.0, 20.0))
        angle = _swing(target, upper, fore, flex)
        shoulder = np.array([0.0, side * shoulder_y, shoulder_z])
        parts += _arm(shoulder, angle, flex, upper, fore, side * hand_out, arm_half, top, skin)
    parts.append(head((0.01 * s, 0.0, h - head_r), head_r, skin))
    if rng.random() < 0.35:  # a backpack
        bag = CLOTH[rng.integers(len(CLOTH))] * 0.85
        parts.append(
            box_part(
                (-0.12 * s - 0.09 * s, 0.0, shoulder_z - 0.24 * s),
                (0.09 * s, torso_half_w * 0.85, 0.2 * s),
                Material.CLOTH,
                bag,
                0.25,
                BAG,
            )
        )
    if rng.random() < 0.35:  # a shoulder bag at the hip, on the forward leg's side
        bag = CLOTH[rng.integers(len(CLOTH))] * 0.75
        parts.append(
            box_part(
                (0.06 * s, lead * (torso_half_w + 0.05 * s), hip_z + 0.02),
                (0.14 * s, 0.045 * s, 0.13 * s),
                Material.CLOTH,
                bag,
                0.25,
                BAG,
            )
        )
    return parts
