"""Class-balanced frame sampling (``data.class_balanced``, the CBGS frame draw)."""

from __future__ import annotations

from collections import Counter

import pytest
import torch

from cod_core.engine.class_balance import class_balanced_order, frame_class_sets
from cod_core.engine.data import FrameOrder, build_dataset
from cod_core.errors import CodInputError

# 10 frames: Car in 9, Pedestrian in 4, Cyclist in 2, frame 9 holds nothing of the classes
FRAME_CLASSES = [
    frozenset({0}), frozenset({0, 1}), frozenset({0}), frozenset({0, 2}), frozenset({0, 1}),
    frozenset({0}), frozenset({0, 1, 2}), frozenset({0}), frozenset({0, 1}), frozenset(),
]  # fmt: skip
TOTAL = 9 + 4 + 2  # sum over classes of the frames that hold it


def members(label: int) -> set[int]:
    return {i for i, classes in enumerate(FRAME_CLASSES) if label in classes}


def test_each_class_gets_total_over_k_draws_from_its_own_frames():
    order = class_balanced_order(FRAME_CLASSES, generator=torch.Generator().manual_seed(3))
    assert len(order) == 3 * (TOTAL // 3)
    assert 9 not in order  # a frame without an object of the classes is never drawn
    # the same draws, made by hand: floor(T / K) from each class's frames, then one permutation
    generator = torch.Generator().manual_seed(3)
    drawn = []
    for label in (0, 1, 2):
        frames = sorted(members(label))
        picks = torch.randint(len(frames), (TOTAL // 3,), generator=generator).tolist()
        drawn += [frames[p] for p in picks]
    permutation = torch.randperm(len(drawn), generator=generator).tolist()
    assert order == [drawn[i] for i in permutation]
    assert class_balanced_order(FRAME_CLASSES, generator=torch.Generator().manual_seed(3)) == order
    assert class_balanced_order(FRAME_CLASSES, generator=torch.Generator().manual_seed(4)) != order


def test_rare_class_frames_come_about_total_over_k_times_their_count():
    generator = torch.Generator().manual_seed(0)
    seen = Counter()
    epochs = 400
    for _ in range(epochs):
        seen.update(class_balanced_order(FRAME_CLASSES, generator=generator))
    cyclist_draws = sum(seen[i] for i in members(2)) / epochs
    # the cyclist frames: 5 draws for cyclists, plus their share of the car and pedestrian draws
    expected = 5 + 5 * 2 / 9 + 5 * 1 / 4
    assert cyclist_draws == pytest.approx(expected, rel=0.05)
    # a plain permutation shows the two cyclist frames twice per epoch
    assert cyclist_draws > 3 * 2


def test_frame_order_draws_one_balanced_epoch_split_over_ranks():
    plain = FrameOrder(10, shuffle=True, seed=5)
    balanced = FrameOrder(10, shuffle=True, seed=5, frame_classes=FRAME_CLASSES)
    assert sorted(plain.indices()) == list(range(10))
    assert len(balanced) == 15 and 9 not in balanced.indices()
    balanced.set_epoch(1)
    other_epoch = balanced.indices()
    balanced.set_epoch(0)
    assert other_epoch != balanced.indices()
    ranks = [
        FrameOrder(10, shuffle=True, seed=5, rank=r, world=2, drop_uneven=True,
                   frame_classes=FRAME_CLASSES)
        for r in range(2)
    ]  # fmt: skip
    assert len(ranks[0]) == len(ranks[1]) == 7
    interleaved = [i for pair in zip(ranks[0].indices(), ranks[1].indices()) for i in pair]
    assert interleaved == balanced.indices()[:14]
    rank0 = ranks[0].indices()
    ranks[0].set_epoch(0, skip=3)
    assert ranks[0].indices() == rank0[3:]
    # the evaluation order (no shuffle) ignores the classes
    assert FrameOrder(10, shuffle=False, seed=0, frame_classes=FRAME_CLASSES).indices() == list(
        range(10)
    )
    with pytest.raises(ValueError, match="9 entries for 10 frames"):
        FrameOrder(10, shuffle=True, seed=0, frame_classes=FRAME_CLASSES[:9])


def test_frame_class_sets_read_only_the_labels(run_config):
    config = run_config('model.class_names=["Car", "Pedestrian", "Cyclist"]')
    frames = build_dataset(config, "train", train=True)
    expected = []
    for frame in frames:
        labels = frame.annotations.labels.tolist()
        expected.append(frozenset(int(x) for x in labels if x >= 0))
    assert any(len(s) > 1 for s in expected)  # the set is not trivial

    def no_points(frame_id):
        raise AssertionError(f"loaded frame {frame_id} with its points")

    frames.load = no_points
    assert frame_class_sets(frames) == expected


def test_a_set_without_objects_of_the_classes_is_refused():
    with pytest.raises(CodInputError, match="no training frame holds an object"):
        frame_class_sets(_Frames([frozenset(), frozenset()]))
    with pytest.raises(CodInputError, match="at least one frame"):
        class_balanced_order([frozenset()], generator=torch.Generator())


class _Frames:
    """Frames without ``load_annotations``: :func:`frame_class_sets` loads each one."""

    def __init__(self, classes):
        self.classes = classes

    def __len__(self):
        return len(self.classes)

    def __getitem__(self, index):
        labels = torch.tensor(sorted(self.classes[index]) or [-1])

        class Frame:
            annotations = type("A", (), {"labels": labels})

        return Frame


def test_frames_without_load_annotations_are_loaded():
    assert frame_class_sets(_Frames([frozenset({1}), frozenset(), frozenset({0, 2})])) == [
        frozenset({1}), frozenset(), frozenset({0, 2})
    ]  # fmt: skip


def test_training_with_class_balanced_sampling(run_config, tmp_path):
    from cod_core.engine import train
    from cod_core.engine.distributed import DistContext
    from cod_core.engine.trainer import _Run

    classes = 'model.class_names=["Car", "Pedestrian", "Cyclist"]'
    plain = _Run(run_config(classes), tmp_path / "plain", DistContext(), resume=False)
    assert plain.order.frame_classes is None
    config = run_config(classes, "data.class_balanced=true")
    run = _Run(config, tmp_path / "probe", DistContext(), resume=False)
    assert run.order.frame_classes == frame_class_sets(run.train_frames)
    assert run.steps_per_epoch == -(-len(run.order) // 2)
    result = train(config, out_dir=tmp_path / "run", progress=False)
    assert result.steps == 6 and not result.interrupted
    # with epochs instead of a step budget, the steps are the plain epochs' steps
    by_epochs = [classes, "optimization.max_steps=0", "optimization.epochs=3"]
    plain = _Run(run_config(*by_epochs), tmp_path / "p3", DistContext(), resume=False)
    balanced = _Run(run_config(*by_epochs, "data.class_balanced=true"), tmp_path / "b3",
                    DistContext(), resume=False)  # fmt: skip
    assert len(balanced.order) != len(plain.order)  # a balanced epoch holds T frames, not n
    assert balanced.total_steps == plain.total_steps == 3 * plain.steps_per_epoch
    assert (tmp_path / "run" / "checkpoints" / "last.pt").is_file()
