"""The ``layout="parking"`` scene: an open car park, cars parked in rows of bays ahead of the rig.

A car-dense scene for training and overfit checks: bays are filled in random order, and a car
is parked only where the sensor still sees most of it and it hides little of the cars already
parked (their bird's-eye angular extents, seen from the sensor, overlap by at most
:data:`MAX_SHADOW_OVERLAP` of the farther car's extent). So most of the cars within ~40 m come
out KITTI-moderate (2D height > 25 px, occlusion <= 1, truncation <= 0.3).

Everything here is in road coordinates ``(s, d)`` (see :mod:`cod_datasets.synthetic.layout`).
"""

from __future__ import annotations

import numpy as np

from cod_datasets.synthetic.layout import RoadLayout
from cod_datasets.synthetic.objects import sample_size
from cod_datasets.synthetic.placement import Placement, PlacementCounts, footprint
from cod_datasets.synthetic.primitives import Material

#: Largest overlap of two parked cars' angular extents (seen from the sensor), as a fraction
#: of the farther car's extent.
MAX_SHADOW_OVERLAP = 0.2
#: Bay rows lie this far ahead of the sensor along the lot (metres).
ROWS_AHEAD = (6.0, 42.0)


def sample_parking_layout(rng: np.random.Generator, *, s_range: tuple[float, float]) -> RoadLayout:
    """An open asphalt lot 32-44 m wide with pavements, kerbs and buildings along both edges.

    One driving aisle down the middle (``lane_centers == [0.0]``: the vehicle rig drives there);
    no crossing road, no lane markings.
    """
    half = float(rng.uniform(16.0, 22.0))
    verge_choices = [Material.GRASS, Material.PAVEMENT, Material.GRASS]
    layout = RoadLayout(
        half_width=half,
        lane_width=2 * half,
        lanes=1,
        markings=False,
        pavement_width=(float(rng.uniform(1.8, 3.0)), float(rng.uniform(1.8, 3.0))),
        kerb_height=float(rng.uniform(0.1, 0.16)),
        cross_s=None,
        cross_half_width=3.0,
        verge=(int(rng.choice(verge_choices)), int(rng.choice(verge_choices))),
        s_range=s_range,
    )
    layout.lane_centers = [0.0]
    return layout


def _bearings(poly: np.ndarray, sensor: np.ndarray) -> tuple[float, float, float]:
    """(lowest, highest) bearing of footprint ``poly`` (4, 2) seen from ``sensor`` (s, d), and
    its distance. Bays are ahead of the sensor, so bearings stay inside (-pi/2, pi/2)."""
    rel = poly - sensor
    angles = np.arctan2(rel[:, 1], rel[:, 0])
    return float(angles.min()), float(angles.max()), float(np.hypot(*rel.mean(axis=0)))


def place_parked_cars(
    layout: RoadLayout,
    counts: PlacementCounts,
    rng: np.random.Generator,
    *,
    sensor: tuple[float, float],
    occupied: list[np.ndarray],
) -> list[Placement]:
    """Up to ``counts.cars`` (drawn) cars in the bays ahead of ``sensor`` (road coordinates).

    Bays: rows across the lot every 6-7 m from :data:`ROWS_AHEAD`, 2.7-3.2 m wide, cars nose in
    or out (yaw 0 or pi). ``counts.van_fraction`` of them are vans. A bay is skipped when the
    car would overlap a footprint of ``occupied`` (appended to) or be hidden by / hide a car
    already parked (:data:`MAX_SHADOW_OVERLAP`).
    """
    sensor_sd = np.asarray(sensor, np.float64)
    s0 = sensor_sd[0] + float(rng.uniform(ROWS_AHEAD[0], ROWS_AHEAD[0] + 3.0))
    row_gap = float(rng.uniform(6.0, 7.0))
    pitch = float(rng.uniform(2.7, 3.2))
    rows = np.arange(s0, sensor_sd[0] + ROWS_AHEAD[1], row_gap)
    limit = layout.half_width - 1.5
    columns = np.arange(-limit + float(rng.uniform(0.0, pitch)), limit, pitch)
    bays = np.stack(np.meshgrid(rows, columns, indexing="ij"), axis=-1).reshape(-1, 2)
    bays = bays[rng.permutation(len(bays))]
    n_cars = int(rng.integers(counts.cars[0], counts.cars[1] + 1))
    blocked = np.asarray(occupied, np.float64).reshape(-1, 4, 2)
    out: list[Placement] = []
    shadows: list[tuple[float, float, float]] = []
    for s_bay, d_bay in bays:
        if len(out) >= n_cars:
            break
        name = "Van" if rng.random() < counts.van_fraction else "Car"
        size = sample_size(name, rng)
        s = float(s_bay + rng.normal(0.0, 0.2))
        d = float(d_bay + rng.normal(0.0, 0.1))
        yaw = float(rng.choice([0.0, np.pi]) + rng.normal(0.0, 0.04))
        poly = footprint(s, d, yaw, size[0], size[1], pad=0.25)
        if _touches(poly, blocked):
            continue
        low, high, dist = _bearings(poly, sensor_sd)
        if any(_hides(low, high, dist, other) for other in shadows):
            continue
        shadows.append((low, high, dist))
        blocked = np.concatenate([blocked, poly[None]])
        occupied.append(poly)
        out.append(Placement(name=name, s=s, d=d, z_bottom=0.0, yaw=yaw, size=size))
    return out


def _hides(low: float, high: float, dist: float, other: tuple[float, float, float]) -> bool:
    """Whether a car spanning bearings [low, high] at ``dist`` and ``other`` shadow each other
    by more than :data:`MAX_SHADOW_OVERLAP` of the farther one's extent."""
    o_low, o_high, o_dist = other
    overlap = min(high, o_high) - max(low, o_low)
    if overlap <= 0.0:
        return False
    far_extent = (high - low) if dist >= o_dist else (o_high - o_low)
    return overlap > MAX_SHADOW_OVERLAP * far_extent


def _touches(poly: np.ndarray, blocked: np.ndarray) -> bool:
    """Whether footprint ``poly`` (4, 2) overlaps any of ``blocked`` (B, 4, 2) (bounding boxes:
    bays are axis-aligned up to a few degrees, so this is tight enough)."""
    if not len(blocked):
        return False
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    b_lo, b_hi = blocked.min(axis=1), blocked.max(axis=1)
    return bool(((lo < b_hi) & (hi > b_lo)).all(axis=1).any())
