"""One synthetic scene: street layout, background, labelled objects and lighting, in the rig frame."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from cod_datasets.synthetic.layout import RoadFrame, RoadLayout, add_background, sample_layout
from cod_datasets.synthetic.near_field import near_field_of
from cod_datasets.synthetic.objects import SceneObject, build_parts, fit_label, margin
from cod_datasets.synthetic.parking import place_parked_cars, sample_parking_layout
from cod_datasets.synthetic.placement import (
    Placement,
    PlacementCounts,
    footprint,
    place_objects,
)
from cod_datasets.synthetic.primitives import FrozenPrimitives, PrimitiveSet, rotation_z
from cod_datasets.synthetic.rigs import SensorRig

#: Scene layouts (:attr:`SceneOptions.layout`).
LAYOUTS: tuple[str, ...] = ("street", "parking")


@dataclass(frozen=True, kw_only=True)
class SceneOptions:
    """Knobs of the scene sampler (``write_synthetic_dataset(**scene_options)`` passes them here).

    Attributes:
        counts: how many objects of each kind to try to place.
        cross_prob: probability of a crossing road in view.
        viewpoint: ``"vehicle"`` (KITTI: the rig drives in the rightmost lane) or ``"pole"``
            (DAIR-V2X-I: the rig stands on a pole at the roadside, looking along the road).
        layout: ``"street"`` (default: a street with traffic, parked cars, people and
            cyclists) or ``"parking"`` (a car-dense open car park: up to ``counts.cars`` cars
            parked in bays ahead of the rig where the sensor sees most of each, so most of
            those within 40 m are KITTI-moderate; people and cyclists as on a street;
            ``cross_prob`` and ``parked_fraction`` unused; see
            :mod:`cod_datasets.synthetic.parking`).
    """

    counts: PlacementCounts = field(default_factory=PlacementCounts)
    cross_prob: float = 0.3
    viewpoint: str = "vehicle"
    layout: str = "street"

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(
                f"unknown scene layout {self.layout!r}; choose one of {', '.join(LAYOUTS)}"
            )

    @classmethod
    def from_kwargs(cls, **kwargs: object) -> SceneOptions:
        """Options from flat keyword arguments (``cars=(2, 6)``, ``cross_prob=0.5``, ...)."""
        count_fields = set(PlacementCounts.__dataclass_fields__)
        counts = {k: kwargs.pop(k) for k in list(kwargs) if k in count_fields}
        unknown = set(kwargs) - set(cls.__dataclass_fields__)
        if unknown:
            known = sorted(count_fields | set(cls.__dataclass_fields__) - {"counts"})
            raise ValueError(f"unknown scene option(s) {sorted(unknown)}; known: {known}")
        return cls(counts=PlacementCounts(**counts), **kwargs)  # type: ignore[arg-type]


@dataclass(frozen=True, kw_only=True)
class Lighting:
    """Sun and sky of a frame (rig frame). ``sun_dir`` points towards the sun."""

    sun_dir: np.ndarray
    sun: float
    ambient: float
    sky_top: np.ndarray
    sky_horizon: np.ndarray
    exposure: float
    haze: float


@dataclass(kw_only=True)
class Scene:
    """Everything the sensors see.

    Attributes:
        prims: all primitives (background and object parts).
        objects: labelled objects; ``prims.object_index`` indexes this list.
        layout: the street (for the ground's material), ``frame`` maps it into the rig frame.
        lighting: sun and sky.
        texture_seed: seed of the procedural textures of this frame.
    """

    prims: FrozenPrimitives
    objects: list[SceneObject]
    layout: RoadLayout
    frame: RoadFrame
    lighting: Lighting
    texture_seed: int


def _lighting(rng: np.random.Generator, frame: RoadFrame) -> Lighting:
    overcast = rng.random() < 0.3
    elevation = np.deg2rad(rng.uniform(20.0, 65.0))
    azimuth = rng.uniform(-np.pi, np.pi)
    sun_dir = np.array(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ]
    )
    if overcast:
        grey = rng.uniform(0.72, 0.88)
        top = np.array([grey, grey, grey * 1.03])
        horizon = np.clip(top * 1.08, 0, 1)
        return Lighting(
            sun_dir=sun_dir,
            sun=float(rng.uniform(0.1, 0.3)),
            ambient=float(rng.uniform(0.75, 0.9)),
            sky_top=top,
            sky_horizon=horizon,
            exposure=float(rng.uniform(0.9, 1.1)),
            haze=float(rng.uniform(0.004, 0.01)),
        )
    top = np.array([0.35, 0.55, 0.85]) * rng.uniform(0.85, 1.1)
    horizon = np.array([0.85, 0.9, 0.95]) * rng.uniform(0.92, 1.05)
    return Lighting(
        sun_dir=sun_dir,
        sun=float(rng.uniform(0.65, 0.95)),
        ambient=float(rng.uniform(0.38, 0.55)),
        sky_top=np.clip(top, 0, 1),
        sky_horizon=np.clip(horizon, 0, 1),
        exposure=float(rng.uniform(0.85, 1.15)),
        haze=float(rng.uniform(0.002, 0.006)),
    )


def _road_frame(
    rng: np.random.Generator, layout: RoadLayout, rig: SensorRig, viewpoint: str
) -> tuple[RoadFrame, np.ndarray]:
    """The road → rig mapping and the rig's own footprint (road coordinates) to keep free."""
    if viewpoint == "vehicle":
        psi = float(rng.normal(0.0, 0.03))
        d_ego = layout.lane_centers[0] + float(rng.normal(0.0, 0.2))
        c, s = np.cos(psi), np.sin(psi)
        offset = -np.array([-s * d_ego, c * d_ego])
        return RoadFrame(psi=psi, offset=offset, ground_z=rig.ground_z), footprint(
            0.5, d_ego, 0.0, 5.0, 2.0
        )
    # Pole at the roadside, looking along the road and slightly across it.
    d_pole = -(layout.half_width + layout.pavement_width[1] * 0.6)
    s_pole = float(rng.uniform(-5.0, 5.0))
    view = float(rng.uniform(0.12, 0.3))  # radians towards the road
    psi = -view
    c, s = np.cos(psi), np.sin(psi)
    offset = -np.array([c * s_pole - s * d_pole, s * s_pole + c * d_pole])
    return RoadFrame(psi=psi, offset=offset, ground_z=rig.ground_z), footprint(
        s_pole, d_pole, 0.0, 1.0, 1.0
    )


def build_scene(rng: np.random.Generator, rig: SensorRig, options: SceneOptions) -> Scene:
    """Sample one scene for ``rig``."""
    vehicle = options.viewpoint == "vehicle"
    s_range = (-45.0, 120.0) if vehicle else (-40.0, 220.0)
    parking = options.layout == "parking"
    if parking:
        layout = sample_parking_layout(rng, s_range=s_range)
    else:
        layout = sample_layout(rng, cross_prob=options.cross_prob, s_range=s_range)
    frame, rig_footprint = _road_frame(rng, layout, rig, options.viewpoint)
    prims = PrimitiveSet()
    # A pole camera looks down on the street from among the roadside trees: keep its first
    # metres of view clear (a vehicle camera looks along the road, between the rows).
    near_field = None if vehicle else near_field_of(rig)
    furniture = add_background(prims, layout, frame, rng, near_field=near_field)
    large = () if vehicle else ("Truck", "Bus")
    keep_out = [rig_footprint, *furniture]
    counts = options.counts
    parked: list[Placement] = []
    if parking:
        sensor = frame.to_road(np.float64(0.0), np.float64(0.0))
        parked = place_parked_cars(
            layout, counts, rng, sensor=(float(sensor[0]), float(sensor[1])), occupied=keep_out
        )
        counts = dataclasses.replace(counts, cars=(0, 0))
    placements = parked + place_objects(layout, counts, rng, keep_out=keep_out, large_names=large)
    objects: list[SceneObject] = []
    for p in placements:
        parts, size = fit_label(build_parts(p.name, p.size, rng), margin(p.name))
        centre = frame.to_rig(np.asarray(p.s), np.asarray(p.d), p.z_bottom + size[2] / 2)
        yaw = float(np.arctan2(np.sin(p.yaw + frame.psi), np.cos(p.yaw + frame.psi)))
        box = np.array([*centre, *size, yaw])
        R = rotation_z(yaw)
        index = len(objects)
        for part in parts:
            prims.add(
                kind=part.kind,
                center=R @ part.center + centre,
                rot=R @ part.rot,
                size=part.size,
                material=part.material,
                color=part.color,
                reflectivity=part.reflectivity,
                object_index=index,
                part=part.part,
            )
        objects.append(SceneObject(name=p.name, box=box, parts=parts))
    return Scene(
        prims=prims.freeze(),
        objects=objects,
        layout=layout,
        frame=frame,
        lighting=_lighting(rng, frame),
        texture_seed=int(rng.integers(0, 2**31 - 1)),
    )
