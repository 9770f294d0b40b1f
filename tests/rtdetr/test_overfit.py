"""Overfit: the tiny RT-DETR learns 8 rendered images to 2D AP (IoU 0.7) >= 90.

Images are rendered here with numpy: a textured background (colour gradient + noise) and
1–4 non-overlapping car-like objects (a coloured body, a dark window band, two dark wheels).
AP is the all-point-interpolated area under the precision/recall curve (PASCAL VOC 2010+),
detections matched greedily by score to unmatched ground truth at IoU >= 0.7.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch

from cod_core.rtdetr import build_criterion, build_postprocessor, build_rtdetr

H, W = 128, 384


def render_scenes(seed: int, n_images: int = 8) -> tuple[torch.Tensor, list[dict]]:
    """``images (n, 3, H, W)`` in [0, 1] and targets with ``boxes`` (normalized cxcywh),
    ``labels`` (all 0, "Car") and ``pixels`` (xyxy pixel boxes, numpy)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    images, targets = [], []
    for _ in range(n_images):
        base = rng.uniform(0.2, 0.6, 3)
        tilt = rng.uniform(-1, 1, 3)
        img = base + 0.15 * (yy / H)[..., None] * tilt + rng.normal(0, 0.03, (H, W, 3))
        boxes: list[np.ndarray] = []
        wanted = int(rng.integers(1, 5))
        for _attempt in range(200):
            if len(boxes) == wanted:
                break
            w = rng.uniform(30, 110)
            h = min(rng.uniform(0.45, 0.8) * w, 70.0)
            x1, y1 = rng.uniform(0, W - w), rng.uniform(0, H - h)
            box = np.array([x1, y1, x1 + w, y1 + h])
            if any(
                min(box[2], o[2]) > max(box[0], o[0]) and min(box[3], o[3]) > max(box[1], o[1])
                for o in boxes
            ):
                continue
            xa, ya, xb, yb = (round(v) for v in box)
            boxes.append(np.array([xa, ya, xb, yb], dtype=np.float64))
            colour = rng.uniform(0, 1, 3)
            img[ya:yb, xa:xb] = colour
            bw, bh = xb - xa, yb - ya
            img[
                ya + int(0.12 * bh) : ya + int(0.4 * bh), xa + int(0.2 * bw) : xb - int(0.2 * bw)
            ] = colour * 0.3 + 0.1
            r = max(2, int(0.12 * bw))
            for cx in (xa + int(0.25 * bw), xb - int(0.25 * bw)):
                img[(xx - cx) ** 2 + (yy - (yb - r)) ** 2 <= r * r] = 0.05
        pixels = np.stack(boxes)
        cxcywh = np.stack(
            [
                (pixels[:, 0] + pixels[:, 2]) / 2 / W,
                (pixels[:, 1] + pixels[:, 3]) / 2 / H,
                (pixels[:, 2] - pixels[:, 0]) / W,
                (pixels[:, 3] - pixels[:, 1]) / H,
            ],
            axis=1,
        )
        images.append(torch.from_numpy(np.clip(img, 0, 1).transpose(2, 0, 1).copy()).float())
        targets.append(
            {
                "boxes": torch.tensor(cxcywh, dtype=torch.float32),
                "labels": torch.zeros(len(pixels), dtype=torch.int64),
                "pixels": pixels,
            }
        )
    return torch.stack(images), targets


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def average_precision(
    detections: list[tuple[np.ndarray, np.ndarray]],
    ground_truth: list[np.ndarray],
    iou_threshold: float = 0.7,
) -> float:
    """AP in percent over all images: ``detections[i] = (boxes (K, 4) xyxy, scores (K,))``,
    ``ground_truth[i] = (M, 4)`` xyxy. All-point interpolation."""
    total = sum(len(g) for g in ground_truth)
    if total == 0:
        raise ValueError("average_precision: no ground truth")
    ranked = sorted(
        (
            (float(s), i, b)
            for i, (boxes, scores) in enumerate(detections)
            for b, s in zip(boxes, scores)
        ),
        key=lambda r: -r[0],
    )
    taken = [np.zeros(len(g), dtype=bool) for g in ground_truth]
    hits = []
    for _, i, box in ranked:
        ious = [_iou(box, g) for g in ground_truth[i]]
        j = int(np.argmax(ious)) if ious else -1
        hit = j >= 0 and ious[j] >= iou_threshold and not taken[i][j]
        if hit:
            taken[i][j] = True
        hits.append(1.0 if hit else 0.0)
    tp = np.cumsum(hits)
    recall = tp / total
    precision = tp / np.arange(1, len(hits) + 1)
    r = np.concatenate([[0.0], recall, [1.0]])
    p = np.concatenate([[0.0], precision, [0.0]])
    p = np.maximum.accumulate(p[::-1])[::-1]
    steps = np.where(r[1:] != r[:-1])[0]
    return float(100.0 * np.sum((r[steps + 1] - r[steps]) * p[steps + 1]))


def test_average_precision_hand_cases():
    gt = [np.array([[0, 0, 10, 10], [20, 0, 30, 10]], dtype=float)]
    perfect = [(gt[0].copy(), np.array([0.9, 0.8]))]
    assert average_precision(perfect, gt) == pytest.approx(100.0)
    # a false positive ranked first: P = 0, 1/2, 2/3 at recalls 0, 1/2, 1 -> AP = (1/2)(2/3)·2 = 2/3
    fp_first = [(np.array([[50, 50, 60, 60], *gt[0]], dtype=float), np.array([0.95, 0.9, 0.8]))]
    assert average_precision(fp_first, gt) == pytest.approx(100 * 2 / 3)
    # a duplicate and a box at IoU 0.5 (< 0.7) do not count: recall 1/2, precision 1 -> 50
    shifted = np.array([[25, 0, 35, 10]], dtype=float)  # IoU 5/15 with the second box
    dup = [(np.array([gt[0][0], gt[0][0], shifted[0]]), np.array([0.9, 0.8, 0.7]))]
    assert average_precision(dup, gt) == pytest.approx(50.0)


def _evaluate(model, post, images, targets) -> float:
    model.eval()
    with torch.no_grad():
        detections = post(model(images))
    model.train()
    return average_precision(
        [(d.boxes.numpy(), d.scores.numpy()) for d in detections], [t["pixels"] for t in targets]
    )


@pytest.mark.slow
@pytest.mark.learning_gate  # CI's learning gate runs it with the fast suite
def test_tiny_overfits_eight_rendered_images():
    torch.manual_seed(0)
    images, targets = render_scenes(seed=0)
    model = build_rtdetr("tiny", num_classes=1).train()
    criterion = build_criterion("tiny", num_classes=1)
    post = build_postprocessor("tiny")
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-4)
    warmup = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: min(1.0, (s + 1) / 50))
    start = time.perf_counter()
    history = []
    for step in range(1, 401):
        losses = criterion(model(images, targets), targets)
        loss = sum(losses.values())
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 0.1)
        optimizer.step()
        warmup.step()
        if step % 25 == 0 and step >= 75:
            ap = _evaluate(model, post, images, targets)
            history.append((step, round(time.perf_counter() - start), round(ap, 1)))
            if ap >= 90.0:
                break
    print(f"overfit history (step, seconds, AP70): {history}")
    assert history[-1][2] >= 90.0, history
