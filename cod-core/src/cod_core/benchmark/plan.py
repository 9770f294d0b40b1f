"""What one ``cod run`` does: its settings, the data it uses, the models it trains and the
predictions it makes — decided once, from the command line, before any stage runs.

Budgets are in frames and optimizer steps, never in wall-clock seconds, so the same command
gives the same numbers on a busy and on an idle machine.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

#: The calibration-noise settings every method is predicted under (names the engine resolves).
NOISE_SETTINGS: tuple[str, ...] = ("none", "paper", "rot", "trans")
NOISE_TITLES: dict[str, str] = {
    "none": "noise-free",
    "paper": "paper noise (rotation + translation)",
    "rot": "rotation only",
    "trans": "translation only",
}
CLASS_NAMES: tuple[str, ...] = ("Car", "Pedestrian", "Cyclist")

#: The fixed extrinsic error ``(degrees, metres)`` written into the synthetic DAIR-V2X-I
#: calibration of ``cod run --dataset dair-v2x-i``: the expected size of one ``paper`` noise
#: draw (0.01 rad and 4.5 cm per axis: sqrt(3) * 0.01 rad = 0.99 degrees, sqrt(3) * 4.5 cm =
#: 7.8 cm). The generator's own default (0.5 degrees, 5 cm) is too small to show the paper's
#: Table II phenomenon: projected through it, the ground-truth boxes of 98 % of the moderate
#: cars still reach IoU 0.7 (synthetic seed 1, ``benchmarks/projection_ceiling.py``; 51 % with
#: this error). Chosen from the noise model alone, never from a model's numbers.
DAIR_CALIBRATION_ERROR: tuple[float, float] = (0.992, 0.078)
BUILTIN_DETECTORS: tuple[str, ...] = ("pointpillars", "second", "pillarnet", "centerpoint")


@dataclass(frozen=True, kw_only=True)
class Budget:
    """Frames and optimizer steps of a run (one entry per trained model kind)."""

    train_frames: int
    val_frames: int
    cod_steps: int
    image_steps: int
    lidar_steps: int
    batch_size: int
    gallery_frames: int = 4

    @property
    def cod_epochs(self) -> float:
        """Passes of COD's steps over the train split (the inverse of :meth:`scaled_to_epochs`)."""
        return self.cod_steps * self.batch_size / self.train_frames

    def scaled_to_epochs(self, epochs: int) -> Budget:
        """The same budget with every model trained for ``epochs`` passes over the train split."""
        steps = max(1, -(-epochs * self.train_frames // self.batch_size))
        return Budget(
            train_frames=self.train_frames,
            val_frames=self.val_frames,
            cod_steps=steps,
            image_steps=steps,
            lidar_steps=steps,
            batch_size=self.batch_size,
            gallery_frames=self.gallery_frames,
        )


#: Default budgets per preset (``quick`` is the smoke look; its numbers are not the benchmark).
#: tiny: every model gets the same number of steps, so that "COD vs the detector trained alone"
#: and "COD vs a separate RT-DETR" compare equal training. 640 steps (8 epochs of the 160 frames)
#: is what fits the issue's 15 minutes on a 2-core AMD EPYC at 2.0 GHz (COD 1.13 s/step beside the
#: other trainings; 1200 steps took 28.5 minutes there). Checked on data of seed 1 only, never on
#: the reported frames (README, "How the recipe was chosen"). PillarNet trains 12 (``TINY_EPOCHS``).
#: tiny's 160 held-out frames (000160-000319; the train frames are the first 160 of the same set,
#: so they do not change with it) are as many as the training frames, as KITTI's own split is
#: about 1:1 (3712 / 3769). 40 frames held 66 moderate Cars and 32 cyclists of data seed 1: the
#: 3D claim's seed-to-seed std over six trainings was 5.5 points there, 3.0 on 160 frames of the
#: same models, for ~45 s more of data, predict and evaluate. Decided on data seed 1 only, by a
#: rule written before (README, "How many validation frames").
BUDGETS: dict[str, Budget] = {
    "tiny": Budget(
        train_frames=160,
        val_frames=160,
        cod_steps=640,
        image_steps=640,
        lidar_steps=640,
        batch_size=2,
    ),
    "quick": Budget(
        train_frames=24,
        val_frames=8,
        cod_steps=40,
        image_steps=40,
        lidar_steps=40,
        batch_size=2,
        gallery_frames=2,
    ),
    "kitti": Budget(
        train_frames=3712, val_frames=3769, cod_steps=0, image_steps=0, lidar_steps=0, batch_size=8
    ),
}
#: Engine settings of one detector's trainings in ``tiny`` (and ``--quick``) runs beyond the
#: engine's ``tiny`` config, as each of OpenPCDet's model configs carries its own OPTIMIZATION
#: block; they reach every training of the run (COD, the detector alone, the separate RT-DETR).
#: pillarnet: peak learning rate 1.5e-3 (the engine's tiny default is 3e-3). Chosen on synthetic
#: data of seed 1 only (``cod run --detector pillarnet --data-seed 1 --seeds 6``), never on the
#: reported frames, by a rule fixed before those runs: adopt it if its six-seed means pass as many
#: of the six claims and floors as 3e-3's and both floor means are higher. Both passed all six;
#: floors 64.1 and 71.8 against 62.9 and 70.4; the detector trained alone no longer collapsed in
#: any seed (Car 3D AP 67.6-75.7 against 25.1-78.1). README, "How the recipe was chosen".
TINY_RECIPES: dict[str, dict[str, Any]] = {"pillarnet": {"optimization.lr": 1.5e-3}}
#: Epochs of a detector's ``tiny`` runs (not ``--quick``) without ``--epochs``, for every model;
#: an explicit ``--epochs 12`` trains the same steps but is another setting in ``run.json``.
#: pillarnet: 12 (960 steps), chosen on synthetic data of seed 1 only by the recipe's rule (``cod
#: run --detector pillarnet --data-seed 1 --epochs 12 --seeds 6``: floors held in 6 and 5 of 6 seeds
#: against 640 steps' 4 and 4). README, "How long PillarNet needs to train" and "How long it takes".
TINY_EPOCHS: dict[str, int] = {"pillarnet": 12}
#: Epochs of the GPU path (``--preset kitti``) when ``--epochs`` is not given.
KITTI_DEFAULT_EPOCHS = 80


@dataclass(frozen=True, kw_only=True)
class Training:
    """One model to train: ``name`` is its folder under ``RUN/train``."""

    name: str
    kind: str  # cod | lidar | image
    calibration_noise: str  # noise augmentation during training
    steps: int
    description: str


@dataclass(frozen=True, kw_only=True)
class Prediction:
    """One prediction of the validation split: ``name`` is its folder under ``RUN/predict``."""

    name: str
    method: str  # cod | projection | matching
    model: str  # the Training whose checkpoint predicts
    image_model: str | None  # the Training of the separate 2D detector (matching)
    noise: str
    label: str  # the row name in the tables


@dataclass(frozen=True, kw_only=True)
class RunSettings:
    """The command line of one ``cod run`` (one detector)."""

    detector: str
    dataset: str = "kitti"
    data_root: Path | None = None
    preset: str = "tiny"
    epochs: int | None = None
    ablation: bool = False
    devices: int = 1
    quick: bool = False
    shared_image_head: bool = False
    class_balanced: bool = False  # every training on CBGS frames (data.class_balanced)
    train_crop: str = "noisy"  # COD's crop under its noise augmentation (data.train_crop)
    seed: int = 0
    data_seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["data_root"] = None if self.data_root is None else str(self.data_root)
        return out


@dataclass(frozen=True, kw_only=True)
class RunPlan:
    """Settings, budget, trainings and predictions of one run."""

    settings: RunSettings
    budget: Budget
    trainings: tuple[Training, ...]
    predictions: tuple[Prediction, ...]
    notes: tuple[str, ...] = field(default=())
    #: engine overrides of every training beyond the budget (``TINY_RECIPES``), ``{key: value}``
    recipe: dict[str, Any] = field(default_factory=dict)

    def training(self, name: str) -> Training:
        return next(t for t in self.trainings if t.name == name)

    def to_dict(self) -> dict[str, Any]:
        return {
            "settings": self.settings.to_dict(),
            "budget": asdict(self.budget),
            "trainings": [asdict(t) for t in self.trainings],
            "predictions": [asdict(p) for p in self.predictions],
            "notes": list(self.notes),
            "recipe": dict(self.recipe),
        }


def choose_budget(settings: RunSettings) -> Budget:
    """The budget of ``settings``: the preset's (or ``quick``), scaled to ``--epochs`` if given,
    else to the detector's ``TINY_EPOCHS`` entry in a ``tiny`` run."""
    if settings.quick:
        budget = BUDGETS["quick"]
    else:
        budget = BUDGETS.get(settings.preset, BUDGETS["tiny"])
    epochs = settings.epochs if settings.epochs is not None else default_epochs(settings)
    return budget if epochs is None else budget.scaled_to_epochs(epochs)


def default_epochs(settings: RunSettings) -> int | None:
    """Epochs of a run without ``--epochs``: the GPU path's ``KITTI_DEFAULT_EPOCHS``, or the
    detector's ``TINY_EPOCHS`` entry in a ``tiny`` run; None keeps the preset's step budget (and
    ``--quick``'s)."""
    if settings.quick:
        return None
    if settings.preset == "kitti":
        return KITTI_DEFAULT_EPOCHS
    return TINY_EPOCHS.get(settings.detector)


def uses_tiny_epochs(settings: RunSettings) -> bool:
    """Whether the run trains the detector's ``TINY_EPOCHS`` (``tiny``, no ``--epochs``, not
    ``--quick``)."""
    return (
        settings.preset == "tiny"
        and settings.epochs is None
        and default_epochs(settings) is not None
    )


def choose_recipe(settings: RunSettings) -> dict[str, Any]:
    """The detector's ``TINY_RECIPES`` entry in a ``tiny`` run (``--quick`` included); none with
    another preset (``kitti``, whose trainings start from the engine's kitti config)."""
    if settings.preset != "tiny":
        return {}
    return dict(TINY_RECIPES.get(settings.detector, {}))


def recipe_line(recipe: Mapping[str, Any]) -> str:
    """``key = value, …`` of a recipe, or what the trainings start from without one."""
    if not recipe:
        return "the engine's tiny config"
    return ", ".join(f"{key} = {value}" for key, value in recipe.items())


def detector_is_trainable(detector: str, preset: str) -> bool:
    """Whether the registered detector has parameters to train (a non-learned plugin, such as
    the example's ``bev-cluster``, has none)."""
    from cod_core.plugins import get_detector

    model = get_detector(detector).build(preset, CLASS_NAMES)
    return any(p.requires_grad for p in model.parameters())


def make_plan(settings: RunSettings, *, detector_trainable: bool = True) -> RunPlan:
    """The trainings and predictions of one run.

    A detector without parameters (``detector_trainable`` False) is not trained alone: the
    projection and matching baselines then use COD's 3D branch, which is the same non-learned
    detector.
    """
    budget = choose_budget(settings)
    trainings = [
        Training(
            name="cod",
            kind="cod",
            calibration_noise="paper",
            steps=budget.cod_steps,
            description=f"COD ({settings.detector} + RT-DETR image head), paper-noise augmentation",
        ),
    ]
    if detector_trainable:
        trainings.append(
            Training(
                name="lidar",
                kind="lidar",
                calibration_noise="none",
                steps=budget.lidar_steps,
                description=f"{settings.detector} alone (the projection and matching baselines)",
            )
        )
    baseline_model = "lidar" if detector_trainable else "cod"
    if not settings.shared_image_head:
        trainings.insert(
            1,
            Training(
                name="image",
                kind="image",
                calibration_noise="none",
                steps=budget.image_steps,
                description="separate RT-DETR (the matching baseline's 2D detector)",
            ),
        )
    if settings.ablation:
        trainings.insert(
            1,
            Training(
                name="cod_clean",
                kind="cod",
                calibration_noise="none",
                steps=budget.cod_steps,
                description="COD trained without calibration noise (ablation)",
            ),
        )
    image_model = "cod" if settings.shared_image_head else "image"
    predictions = []
    for noise in NOISE_SETTINGS:
        predictions.append(
            Prediction(
                name=f"projection-{noise}",
                method="projection",
                model=baseline_model,
                image_model=None,
                noise=noise,
                label="projection",
            )
        )
        predictions.append(
            Prediction(
                name=f"matching-{noise}",
                method="matching",
                model=baseline_model,
                image_model=image_model,
                noise=noise,
                label="matching",
            )
        )
        if settings.ablation:
            predictions.append(
                Prediction(
                    name=f"cod_clean-{noise}",
                    method="cod",
                    model="cod_clean",
                    image_model=None,
                    noise=noise,
                    label="COD (trained without noise)",
                )
            )
        predictions.append(
            Prediction(
                name=f"cod-{noise}",
                method="cod",
                model="cod",
                image_model=None,
                noise=noise,
                label="COD",
            )
        )
    # COD's 3D branch on its own (its raw detections, 2D boxes projected): tells the 3D branch's
    # training apart from the fusion's final scoring in the "3D AP vs the detector alone" claim
    predictions.append(
        Prediction(
            name="cod3d-none",
            method="projection",
            model="cod",
            image_model=None,
            noise="none",
            label="COD's 3D branch alone (raw detections)",
        )
    )
    notes = []
    if settings.quick:
        notes.append(
            "--quick: a smoke look with a few frames and steps; its numbers are NOT the benchmark."
        )
    notes.append(
        "matching's 2D detector: "
        + (
            "the COD model's own top-k (image-only) branch (--shared-image-head)"
            if settings.shared_image_head
            else "a separate RT-DETR trained on the same frames"
        )
    )
    if settings.class_balanced:
        notes.append(
            "training frames: class-balanced (--class-balanced: CBGS draws, a rare class's "
            "frames more often; the same steps)"
        )
    if settings.train_crop == "given":
        notes.append(
            "COD's training crops the points through the files' calibration (--train-crop given): "
            "its noise reaches only the queries' projection; its 3D branch trains as the detector "
            "alone (bit for bit on a CPU)"
        )
    if not detector_trainable:
        notes.append(
            f"{settings.detector} has no parameters: it is not trained alone; the projection and "
            "matching baselines use COD's 3D branch, the same non-learned detector"
        )
    recipe = choose_recipe(settings)
    chosen_here = (settings.data_root is None and settings.dataset == "kitti"
                   and settings.data_seed == 1)  # fmt: skip
    where_chosen = "chosen on synthetic KITTI-format data of seed 1" + (
        ": these frames)" if chosen_here else ", never on these frames)"
    )
    if recipe:
        notes.append(
            f"{settings.detector}'s training recipe, every model: "
            + recipe_line(recipe)
            + " (beyond the engine's tiny config; "
            + where_chosen
        )
    if uses_tiny_epochs(settings):
        tiny = BUDGETS["tiny"]
        # epochs count the synthetic train split; a --data-root run is told its steps only
        if settings.data_root is None:
            length = f"{budget.cod_epochs:g} epochs ({budget.cod_steps} steps; "
            others = f"{tiny.cod_epochs:g} epochs"
        else:
            length, others = f"{budget.cod_steps} steps (", f"{tiny.cod_steps} steps"
        notes.append(
            f"{settings.detector}'s training length, every model: {length}the tiny preset's "
            f"other detectors train {others}; " + where_chosen
        )
    return RunPlan(
        settings=settings,
        budget=budget,
        trainings=tuple(trainings),
        predictions=tuple(predictions),
        notes=tuple(notes),
        recipe=recipe,
    )
