"""Hungarian matcher against brute-force enumeration of all assignments."""

from __future__ import annotations

import itertools

import torch

from cod_core.rtdetr.matcher import HungarianMatcher
from cod_core.rtdetr.targets import DetectionTarget


def _random_target(g, m, num_classes):
    centres = torch.rand(m, 2, generator=g) * 0.6 + 0.2
    sizes = torch.rand(m, 2, generator=g) * 0.3 + 0.05
    labels = torch.randint(0, num_classes, (m,), generator=g)
    return DetectionTarget(boxes=torch.cat([centres, sizes], 1), labels=labels)


def test_matches_brute_force_on_small_random_problems():
    g = torch.Generator().manual_seed(1)
    matcher = HungarianMatcher()
    for trial in range(40):
        q = int(torch.randint(1, 7, (1,), generator=g))
        m = int(torch.randint(0, min(q, 4) + 1, (1,), generator=g))
        c = 3
        logits = torch.randn(1, q, c, generator=g) * 2
        boxes = torch.cat(
            [
                torch.rand(1, q, 2, generator=g) * 0.6 + 0.2,
                torch.rand(1, q, 2, generator=g) * 0.3 + 0.05,
            ],
            -1,
        )
        target = _random_target(g, m, c)
        ((rows, cols),) = matcher(logits, boxes, [target])
        assert len(rows) == len(cols) == m, trial
        if m == 0:
            continue
        cost = matcher.cost_matrix(logits[0], boxes[0], target)
        got = cost[rows, cols].sum().item()
        best = min(
            sum(cost[perm[j], j].item() for j in range(m))
            for perm in itertools.permutations(range(q), m)
        )
        assert abs(got - best) < 1e-5, (trial, got, best)
        assert sorted(cols.tolist()) == list(range(m))


def test_cost_prefers_the_exact_box_and_class():
    target = DetectionTarget(boxes=torch.tensor([[0.5, 0.5, 0.2, 0.2]]), labels=torch.tensor([1]))
    boxes = torch.tensor([[[0.2, 0.2, 0.1, 0.1], [0.5, 0.5, 0.2, 0.2], [0.5, 0.5, 0.2, 0.2]]])
    logits = torch.tensor([[[0.0, 5.0], [0.0, 5.0], [5.0, -5.0]]])  # query 2 scores the wrong class
    ((rows, cols),) = HungarianMatcher()(logits, boxes, [target])
    assert rows.tolist() == [1] and cols.tolist() == [0]


def test_invalid_queries_are_never_matched():
    g = torch.Generator().manual_seed(2)
    target = _random_target(g, 2, 2)
    logits = torch.randn(1, 5, 2, generator=g)
    boxes = target.boxes[None].repeat(1, 3, 1)[:, :5]  # queries 0,1 are exact, 2,3 too
    valid = torch.tensor([[False, False, True, True, True]])
    ((rows, _),) = HungarianMatcher()(logits, boxes, [target], valid)
    assert set(rows.tolist()) <= {2, 3, 4} and len(rows) == 2
