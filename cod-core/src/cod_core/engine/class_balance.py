"""Class-balanced frame sampling (``data.class_balanced``): the frame draw of CBGS.

Zhu et al., *Class-balanced Grouping and Sampling for Point Cloud 3D Object Detection* (2019),
resample the training frames so that each class is seen in about the same number of frames:
with ``S_c`` the frames holding at least one object of class ``c`` and ``T = sum_c |S_c|``,
an epoch draws ``floor(T / K)`` frames with replacement from each ``S_c`` (K: the classes
present in the split), then shuffles them. A rare class's frames come ``T / (K |S_c|)`` times per
epoch on average; a frame with objects of several classes can be drawn for each of them; a
frame with no object of the training classes is not drawn. These are the per-class counts of
mmdetection3d's ``CBGSDataset``, which draws once when the dataset is built and divides by
every configured class; here each epoch draws anew from its ``(seed, epoch)`` generator.

The number of optimizer steps never changes: with ``optimization.max_steps`` it is that number;
with ``optimization.epochs`` it is the epochs of the plain order's length (the trainer), so a
balanced epoch, which holds about T frames rather than the split's n, only moves where the
epochs end.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

import torch

from cod_core.errors import CodInputError

__all__ = ["class_balanced_order", "frame_class_sets"]


def frame_class_sets(frames: Sequence) -> list[frozenset[int]]:
    """Each training frame's classes: the label indices (into ``model.class_names``) of its
    objects, ignored objects (``Van``, ``DontCare``, ...) left out.

    Reads only the labels where the dataset offers ``load_annotations(frame_id)`` (every
    ``FrameSequence``), else loads each frame.

    Raises:
        CodInputError: no frame holds an object of the training classes.
    """
    ids = getattr(frames, "frame_ids", None)
    read_labels = getattr(frames, "load_annotations", None)
    sets: list[frozenset[int]] = []
    for index in range(len(frames)):
        if ids is not None and read_labels is not None:
            annotations = read_labels(ids[index])
        else:
            annotations = frames[index].annotations
        if annotations is None:
            sets.append(frozenset())
            continue
        labels = torch.as_tensor(annotations.labels).reshape(-1).tolist()
        sets.append(frozenset(int(label) for label in labels if label >= 0))
    if not any(sets):
        raise CodInputError(
            "data.class_balanced: no training frame holds an object of the training classes"
        )
    return sets


def class_balanced_order(
    frame_classes: Sequence[Collection[int]], *, generator: torch.Generator
) -> list[int]:
    """One epoch's frame indices (CBGS draw, then shuffled), reproducible from ``generator``.

    Args:
        frame_classes: per frame, the class indices it holds (:func:`frame_class_sets`).
        generator: the seeded generator of this epoch.

    Returns:
        ``K * floor(T / K)`` indices into ``frame_classes`` (see the module docstring).
    """
    members: dict[int, list[int]] = {}
    for index, classes in enumerate(frame_classes):
        for label in sorted(set(classes)):
            members.setdefault(label, []).append(index)
    if not members:
        raise CodInputError("class-balanced sampling needs at least one frame with an object")
    total = sum(len(frames) for frames in members.values())
    per_class = total // len(members)
    drawn: list[int] = []
    for label in sorted(members):
        frames = torch.tensor(members[label])
        picks = torch.randint(len(frames), (per_class,), generator=generator)
        drawn.extend(frames[picks].tolist())
    shuffle = torch.randperm(len(drawn), generator=generator).tolist()
    return [drawn[i] for i in shuffle]
