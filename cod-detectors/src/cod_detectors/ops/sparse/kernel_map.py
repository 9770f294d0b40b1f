"""Kernel maps (spconv's "indice pairs") built by hashing voxel coordinates, in pure torch.

A site ``[b, c_1 .. c_D]`` of a grid ``spatial_shape = [S_1 .. S_D]`` is hashed to the int64 key
``((b * S_1 + c_1) * S_2 + c_2) ...``; neighbours are looked up by ``torch.searchsorted`` on the
sorted keys of the input sites, for all kernel offsets at once.

Kernel offsets ``k`` run row-major over the kernel (``[k_1 .. k_D]``, last dimension fastest),
the order of spconv's KRSC weight ``(out, *kernel, in)``.

- Submanifold: output sites = input sites; output ``o`` takes input ``i = o + (k - K // 2) * d``.
- Regular: output ``o`` takes input ``i`` when ``o * s - p + k * d = i``; the active outputs are
  all sites reached from some input, sorted by key (batch, then row-major position).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import torch

from cod_detectors.ops.sparse.tensor import SparseTensorError


@dataclass(kw_only=True)
class KernelMap:
    """Input/output row pairs per kernel offset, for one convolution geometry.

    ``pairs`` holds ``(offset_index, in_rows, out_rows)`` for every non-empty offset (int64 row
    numbers into the input features and the output features). ``identity_offset`` is the
    centre offset of a submanifold map, whose pairs are the identity and are not stored.
    """

    indices: torch.Tensor  # (N_in, 1 + D) int32, input sites
    out_indices: torch.Tensor  # (N_out, 1 + D) int32, output sites
    spatial_shape: list[int]
    out_spatial_shape: list[int]
    pairs: list[tuple[int, torch.Tensor, torch.Tensor]]
    identity_offset: int | None
    is_subm: bool
    ksize: list[int]
    stride: list[int]
    padding: list[int]
    dilation: list[int]
    kernel_volume: int = field(default=0)

    def __post_init__(self) -> None:
        volume = 1
        for k in self.ksize:
            volume *= k
        self.kernel_volume = volume

    @property
    def num_in(self) -> int:
        return int(self.indices.shape[0])

    @property
    def num_out(self) -> int:
        return int(self.out_indices.shape[0])


def conv_output_shape(
    spatial_shape: Sequence[int],
    ksize: Sequence[int],
    stride: Sequence[int],
    padding: Sequence[int],
    dilation: Sequence[int],
) -> list[int]:
    """Grid size after a regular convolution: ``(S + 2p - d (k - 1) - 1) // s + 1`` per axis."""
    out = []
    for s, k, st, p, d in zip(spatial_shape, ksize, stride, padding, dilation):
        size = (s + 2 * p - d * (k - 1) - 1) // st + 1
        if size <= 0:
            raise SparseTensorError(
                f"sparse conv: grid {list(spatial_shape)} is too small for kernel {list(ksize)},"
                f" stride {list(stride)}, padding {list(padding)}, dilation {list(dilation)}"
            )
        out.append(size)
    return out


def kernel_offsets(ksize: Sequence[int], device: torch.device) -> torch.Tensor:
    """All kernel positions ``(K, D)`` int64, row-major (last axis fastest)."""
    axes = [torch.arange(k, device=device, dtype=torch.int64) for k in ksize]
    grids = torch.meshgrid(*axes, indexing="ij")
    return torch.stack([g.reshape(-1) for g in grids], dim=1)


def linearize(batch: torch.Tensor, coords: torch.Tensor, shape: Sequence[int]) -> torch.Tensor:
    """Keys ``(...)`` int64 of ``batch (...)`` and ``coords (..., D)`` on a grid ``shape``."""
    key = batch.to(torch.int64)
    for d, size in enumerate(shape):
        key = key * int(size) + coords[..., d]
    return key


def delinearize(keys: torch.Tensor, shape: Sequence[int]) -> torch.Tensor:
    """Inverse of :func:`linearize`: ``(M,)`` keys to ``(M, 1 + D)`` int32 ``[batch, *coords]``."""
    cols = []
    rest = keys
    for size in reversed(list(shape)):
        cols.append(rest % int(size))
        rest = rest // int(size)
    cols.append(rest)
    return torch.stack(cols[::-1], dim=1).to(torch.int32)


def check_indices(indices: torch.Tensor, shape: Sequence[int]) -> None:
    """Clear error when a site lies outside ``[0, shape)`` or has a negative batch index."""
    if indices.shape[0] == 0:
        return
    low = indices.amin(dim=0)
    high = indices.amax(dim=0)
    bound = torch.tensor([2**31 - 1, *shape], device=indices.device)
    bad = bool(((low < 0) | (high.long() >= bound)).any())
    if bad:
        raise SparseTensorError(
            f"SparseConvTensor: indices span {low.tolist()}..{high.tolist()}, outside the grid"
            f" {list(shape)} (columns [batch, *coords])"
        )


def _sorted_keys(indices: torch.Tensor, shape: Sequence[int]) -> tuple[torch.Tensor, torch.Tensor]:
    idx = indices.long()
    keys = linearize(idx[:, 0], idx[:, 1:], shape)
    sorted_keys, order = torch.sort(keys)
    if sorted_keys.numel() > 1 and bool((sorted_keys[1:] == sorted_keys[:-1]).any()):
        raise SparseTensorError("SparseConvTensor: indices contain duplicate sites")
    return sorted_keys, order


def _per_offset(parts: list[torch.Tensor], combine) -> torch.Tensor:
    """Combine per-axis ``(K_d, N)`` tensors into ``(K, N)``, K row-major over the axes."""
    out = parts[0]
    for part in parts[1:]:
        rows = out.shape[0] * part.shape[0]
        out = combine(out[:, None, :], part[None, :, :]).reshape(rows, -1)
    return out


def _split_by_offset(
    mask: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, list[int]]:
    """``mask (K, N)`` bool → (flat positions, offset ids, row ids, counts per offset).

    Offset-major, rows ascending within an offset; ``flat = offset * N + row``.
    """
    n = mask.shape[1]
    flat = mask.reshape(-1).nonzero().squeeze(1)
    counts = mask.sum(dim=1).tolist()
    k_ids = torch.div(flat, n, rounding_mode="floor") if n > 0 else flat
    return flat, k_ids, flat - k_ids * n, counts


def _row_strides(shape: Sequence[int]) -> list[int]:
    strides, acc = [], 1
    for size in reversed(list(shape)):
        strides.append(acc)
        acc *= int(size)
    return strides[::-1]


def _lookup_offsets(
    sorted_keys: torch.Tensor,
    shifts: list[torch.Tensor],
    kernel_last: int,
    dilation_last: int,
    count: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Positions ``(count, N)`` in ``sorted_keys`` of ``sorted_keys + shift_k`` and hit masks.

    With dilation 1 along the last axis, the keys of one row of the kernel are consecutive
    integers, so one ``searchsorted`` per kernel row suffices: the position of ``q + 1`` is
    the position of ``q`` plus one when ``q`` is present.
    """
    n = sorted_keys.shape[0]
    if dilation_last != 1 or kernel_last == 1:
        queries = sorted_keys[None, :] + _per_offset(shifts, torch.add)[:count]
        pos = torch.searchsorted(sorted_keys, queries)
        safe = pos.clamp(max=n - 1)
        return safe, (pos < n) & (sorted_keys[safe] == queries)
    rows = count // kernel_last + 1
    row_shift = _per_offset(shifts[:-1], torch.add)[:rows] if len(shifts) > 1 else shifts[0][:1] * 0
    first = sorted_keys[None, :] + row_shift + shifts[-1][0]  # (rows, N): last-axis offset 0
    pos = torch.searchsorted(sorted_keys, first)
    positions, hits = [], []
    for j in range(kernel_last):
        safe = pos.clamp(max=n - 1)
        hit = (pos < n) & (sorted_keys[safe] == first + j)
        positions.append(safe)
        hits.append(hit)
        pos = pos + hit
    stacked_pos = torch.stack(positions, dim=1).reshape(rows * kernel_last, n)[:count]
    stacked_hit = torch.stack(hits, dim=1).reshape(rows * kernel_last, n)[:count]
    return stacked_pos, stacked_hit


def build_subm_map(
    indices: torch.Tensor,
    spatial_shape: Sequence[int],
    ksize: Sequence[int],
    dilation: Sequence[int],
) -> KernelMap:
    """Submanifold kernel map of ``indices (N, 1 + D)`` (odd kernel sizes only).

    Offsets ``k`` and ``K - 1 - k`` are mirror images, so only the first half is searched:
    pair ``(i -> o)`` at offset ``k`` gives pair ``(o -> i)`` at offset ``K - 1 - k``.
    Bounds checks and key shifts are separable per axis, so only ``(K, N)`` additions and
    one ``searchsorted`` of ``K / 2 * N`` keys are done.
    """
    if any(k % 2 == 0 for k in ksize):
        raise SparseTensorError(f"submanifold conv needs odd kernel sizes, got {list(ksize)}")
    shape = [int(s) for s in spatial_shape]
    check_indices(indices, shape)
    device = indices.device
    volume = 1
    for k in ksize:
        volume *= k
    centre = volume // 2
    pairs: list[tuple[int, torch.Tensor, torch.Tensor]] = []
    n = indices.shape[0]
    if centre > 0 and n > 0:
        sorted_keys, order = _sorted_keys(indices, shape)
        idx = indices.long()[order]  # sites in key order: every query row below is sorted
        strides = _row_strides(shape)
        shifts, inside = [], []
        for d, (k, dil, size, stride) in enumerate(zip(ksize, dilation, shape, strides)):
            delta = (torch.arange(k, device=device) - k // 2) * int(dil)  # (K_d,)
            pos = idx[None, :, 1 + d] + delta[:, None]  # (K_d, N)
            inside.append((pos >= 0) & (pos < size))
            shifts.append((delta * stride)[:, None])
        valid = _per_offset(inside, torch.logical_and)[:centre]  # (c, N)
        pos, hit = _lookup_offsets(sorted_keys, shifts, ksize[-1], int(dilation[-1]), centre)
        found = valid & hit
        flat, _, sorted_rows, counts = _split_by_offset(found)
        out_rows = order.index_select(0, sorted_rows)
        in_rows = order.index_select(0, pos.reshape(-1).index_select(0, flat))
        out_split = torch.split(out_rows, counts)
        in_split = torch.split(in_rows, counts)
        mirrored = []
        for k in range(centre):
            if counts[k] == 0:
                continue
            pairs.append((k, in_split[k], out_split[k]))
            mirrored.append((volume - 1 - k, out_split[k], in_split[k]))
        pairs.extend(reversed(mirrored))
    ones = [1] * len(shape)
    return KernelMap(
        indices=indices,
        out_indices=indices,
        spatial_shape=shape,
        out_spatial_shape=shape,
        pairs=pairs,
        identity_offset=centre,
        is_subm=True,
        ksize=list(ksize),
        stride=ones,
        padding=[0] * len(shape),
        dilation=list(dilation),
    )


def build_regular_map(
    indices: torch.Tensor,
    spatial_shape: Sequence[int],
    ksize: Sequence[int],
    stride: Sequence[int],
    padding: Sequence[int],
    dilation: Sequence[int],
) -> KernelMap:
    """Regular (strided) kernel map of ``indices (N, 1 + D)``; output sites sorted by key.

    ``o * s = i + p - k * d`` is solved per axis (``(K_d, N)``), then combined over axes.
    """
    shape = [int(s) for s in spatial_shape]
    check_indices(indices, shape)
    out_shape = conv_output_shape(shape, ksize, stride, padding, dilation)
    device = indices.device
    idx = indices.long()
    parts, oks = [], []
    for d, (k, st, p, dil, size, row) in enumerate(
        zip(ksize, stride, padding, dilation, out_shape, _row_strides(out_shape))
    ):
        t = idx[None, :, 1 + d] + p - (torch.arange(k, device=device) * int(dil))[:, None]
        if st == 1:
            o, ok = t, (t >= 0) & (t < size)
        else:
            o = torch.div(t, int(st), rounding_mode="floor")
            ok = (o * int(st) == t) & (o >= 0) & (o < size)
        parts.append(o * row)
        oks.append(ok)
    valid = _per_offset(oks, torch.logical_and)  # (K, N)
    flat, _, in_rows, counts = _split_by_offset(valid)
    offset_key = _per_offset(parts, torch.add).reshape(-1)
    out_size = 1
    for size in out_shape:
        out_size *= size
    batch_key = idx[:, 0] * out_size
    out_keys = offset_key.index_select(0, flat) + batch_key.index_select(0, in_rows)
    unique_keys, out_rows = torch.unique(out_keys, sorted=True, return_inverse=True)
    out_indices = delinearize(unique_keys, out_shape)
    in_split = torch.split(in_rows, counts)
    out_split = torch.split(out_rows, counts)
    pairs = [(k, in_split[k], out_split[k]) for k in range(len(counts)) if counts[k] > 0]
    return KernelMap(
        indices=indices,
        out_indices=out_indices,
        spatial_shape=shape,
        out_spatial_shape=out_shape,
        pairs=pairs,
        identity_offset=None,
        is_subm=False,
        ksize=list(ksize),
        stride=list(stride),
        padding=list(padding),
        dilation=list(dilation),
    )
