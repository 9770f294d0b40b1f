"""The devkit's greedy ground-truth ↔ detection assignment, vectorized over all frames.

``evaluate_object.cpp`` (``computeStatistics``) walks the ground truth of a frame in file
order; each object takes one still unassigned detection among those overlapping it by more
than the minimum overlap:

- first pass (``compute_fp = false``, collecting scores for the recall thresholds): the
  candidate with the highest score (first one on ties);
- second pass (``compute_fp = true``, once per score threshold, detections below it left
  out): the candidate with the largest overlap among detections that are not ignored
  (first one on ties), else the first candidate that is ignored (too small).

The choice of one ground-truth object only depends on earlier ones through detections
that are candidates of several objects. So the ground truth whose candidates are all
private is assigned for all frames and all thresholds at once, and only the objects that
share a candidate are walked, by their rank among such objects in their frame — a handful
of numpy rounds instead of a Python loop over frames, objects and thresholds.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

__all__ = ["Candidates", "first_pass_scores", "second_pass_counts"]

NO_DETECTION = (
    -10000000.0
)  # the devkit's initial "valid_detection" score (NO_DETECTION = -10000000)


@dataclass(kw_only=True, eq=False)
class Candidates:
    """Ground-truth/detection pairs above the minimum overlap, ordered by (gt, det).

    ``gt`` (P,) and ``det`` (P,) are global indices into the ground-truth and detection
    tables; ``overlap`` (P,) the metric's overlap. Pairs with an ignored ground truth of
    another class (-1) or a detection of another class (-1) are already left out.
    """

    gt: np.ndarray
    det: np.ndarray
    overlap: np.ndarray


# choose(sub, starts, avail) -> (T, G) position into ``sub`` of the chosen pair, or -1
Chooser = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def _starts(keys: np.ndarray) -> np.ndarray:
    change = np.empty(keys.shape[0], dtype=bool)
    change[0] = True
    np.not_equal(keys[1:], keys[:-1], out=change[1:])
    return np.flatnonzero(change)


def _greedy(
    cand: Candidates,
    *,
    gt_frame: np.ndarray,
    n_gt: int,
    avail_base: np.ndarray | None,
    choose: Chooser,
    n_rows: int,
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Run the assignment; yields ``(gt_ids (G,), det_ids (T, G))`` with -1 for "none".

    ``avail_base`` (T, P) says which pairs may be used at all (score threshold), or None.
    """
    p = cand.gt.shape[0]
    if p == 0:
        return
    det_count = np.bincount(cand.det)
    shared_det = det_count[cand.det] > 1
    gt_conflict = np.zeros(n_gt, dtype=bool)
    gt_conflict[cand.gt[shared_det]] = True
    pair_conflict = gt_conflict[cand.gt]

    def run(sub: np.ndarray, avail: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        starts = _starts(cand.gt[sub])
        pos = choose(sub, starts, avail)
        det = np.where(pos >= 0, cand.det[sub[np.maximum(pos, 0)]], -1)
        return cand.gt[sub[starts]], det

    free = np.flatnonzero(~pair_conflict)
    if free.size:
        avail = (
            np.ones((n_rows, free.size), dtype=bool) if avail_base is None else avail_base[:, free]
        )
        yield run(free, avail)

    conf = np.flatnonzero(pair_conflict)
    if not conf.size:
        return
    conf_gts = np.unique(cand.gt[conf])
    frames = gt_frame[conf_gts]
    rank_of_gt = np.zeros(n_gt, dtype=np.int64)
    rank_of_gt[conf_gts] = np.arange(conf_gts.size) - np.searchsorted(frames, frames, side="left")
    pair_rank = rank_of_gt[cand.gt[conf]]
    local_dets, local = np.unique(cand.det[conf], return_inverse=True)
    local_of_pair = np.zeros(p, dtype=np.int64)
    local_of_pair[conf] = local
    assigned = np.zeros((n_rows, local_dets.size), dtype=bool)
    for r in range(int(pair_rank.max()) + 1):
        sub = conf[pair_rank == r]
        avail = ~assigned[:, local_of_pair[sub]]
        if avail_base is not None:
            avail &= avail_base[:, sub]
        starts = _starts(cand.gt[sub])
        pos = choose(sub, starts, avail)
        chosen = pos >= 0
        safe = sub[np.maximum(pos, 0)]
        hit_rows, hit_cols = np.nonzero(chosen)
        assigned[hit_rows, local_of_pair[safe[hit_rows, hit_cols]]] = True
        yield cand.gt[sub[starts]], np.where(chosen, cand.det[safe], -1)


def _segment_first(mask: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """(T, G) first position per segment where ``mask`` (T, S) holds, else -1."""
    s = mask.shape[1]
    pos = np.where(mask, np.arange(s)[None, :], s)
    first = np.minimum.reduceat(pos, starts, axis=1)
    return np.where(first < s, first, -1)


def _segment_ids(starts: np.ndarray, size: int) -> np.ndarray:
    ids = np.zeros(size, dtype=np.int64)
    ids[starts[1:]] = 1
    return np.cumsum(ids)


def first_pass_scores(
    cand: Candidates,
    *,
    gt_frame: np.ndarray,
    ig_gt: np.ndarray,
    ig_det: np.ndarray,
    score: np.ndarray,
) -> np.ndarray:
    """Scores of the true positives of the first pass (the devkit's ``v``), unsorted."""
    pair_score = score[cand.det]

    def choose(sub: np.ndarray, starts: np.ndarray, avail: np.ndarray) -> np.ndarray:
        key = np.where(avail, pair_score[sub][None, :], -np.inf)
        best = np.maximum.reduceat(key, starts, axis=1)
        seg = _segment_ids(starts, sub.size)
        first = _segment_first(avail & (key == best[:, seg]), starts)
        return np.where(best > NO_DETECTION, first, -1)

    out = []
    for gts, det in _greedy(
        cand, gt_frame=gt_frame, n_gt=ig_gt.shape[0], avail_base=None, choose=choose, n_rows=1
    ):
        det = det[0]
        has = det >= 0
        safe = np.where(has, det, 0)
        tp = has & (ig_gt[gts] == 0) & (ig_det[safe] == 0)
        out.append(score[det[tp]])
    return np.concatenate(out) if out else np.zeros((0,))


def second_pass_counts(
    cand: Candidates,
    *,
    thresholds: np.ndarray,
    gt_frame: np.ndarray,
    ig_gt: np.ndarray,
    ig_det: np.ndarray,
    score: np.ndarray,
    dc_hit: np.ndarray,
    gt_alpha: np.ndarray | None = None,
    det_alpha: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """TP, FP, FN and summed orientation similarity for each threshold, over all frames.

    ``thresholds`` (T,). ``dc_hit`` (n_det,) marks detections whose overlap with a
    DontCare region exceeds the minimum overlap; when unassigned they are neither FP nor
    TP (the devkit's "stuff" areas). Returns arrays of shape (T,) under ``tp``, ``fp``,
    ``fn`` and ``similarity`` (zeros unless both alpha arrays are given).
    """
    t = thresholds.shape[0]
    tp = np.zeros(t, dtype=np.int64)
    fn = np.zeros(t, dtype=np.int64)
    assigned_valid = np.zeros(t, dtype=np.int64)
    similarity = np.zeros(t)
    pair_score = score[cand.det]
    pair_valid = ig_det[cand.det] == 0
    pair_small = ig_det[cand.det] == 1
    avail_base = pair_score[None, :] >= thresholds[:, None]

    def choose(sub: np.ndarray, starts: np.ndarray, avail: np.ndarray) -> np.ndarray:
        m0 = avail & pair_valid[sub][None, :]
        key = np.where(m0, cand.overlap[sub][None, :], -1.0)
        best = np.maximum.reduceat(key, starts, axis=1)
        seg = _segment_ids(starts, sub.size)
        first0 = _segment_first(m0 & (key == best[:, seg]), starts)
        first1 = _segment_first(avail & pair_small[sub][None, :], starts)
        return np.where(first0 >= 0, first0, first1)

    seen_gt = np.zeros(ig_gt.shape[0], dtype=bool)
    for gts, det in _greedy(
        cand,
        gt_frame=gt_frame,
        n_gt=ig_gt.shape[0],
        avail_base=avail_base,
        choose=choose,
        n_rows=t,
    ):
        seen_gt[gts] = True
        has = det >= 0
        safe = np.where(has, det, 0)
        d_valid = ig_det[safe] == 0
        g_valid = (ig_gt[gts] == 0)[None, :]
        is_tp = has & g_valid & d_valid
        tp += is_tp.sum(axis=1)
        fn += (~has & g_valid).sum(axis=1)
        assigned_valid += (has & d_valid & ~dc_hit[safe]).sum(axis=1)
        if gt_alpha is not None and det_alpha is not None:
            delta = gt_alpha[gts][None, :] - det_alpha[safe]
            similarity += np.where(is_tp, (1.0 + np.cos(delta)) / 2.0, 0.0).sum(axis=1)
    fn += int(((ig_gt == 0) & ~seen_gt).sum())

    countable = np.sort(score[(ig_det == 0) & ~dc_hit])
    above = countable.size - np.searchsorted(countable, thresholds, side="left")
    fp = above - assigned_valid
    return {"tp": tp, "fp": fp, "fn": fn, "similarity": similarity}
