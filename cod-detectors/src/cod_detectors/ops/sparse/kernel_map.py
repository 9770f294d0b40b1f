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


def _sorted_keys(indices: torch.Tensor, shape: Sequence[int]) -> tuple[torch.Tensor, torch.Tensor]:
    idx = indices.long()
    keys = linearize(idx[:, 0], idx[:, 1:], shape)
    sorted_keys, order = torch.sort(keys)
    if sorted_keys.numel() > 1 and bool((sorted_keys[1:] == sorted_keys[:-1]).any()):
        raise SparseTensorError("SparseConvTensor: indices contain duplicate sites")
    return sorted_keys, order


def _split_by_offset(
    mask_t: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, list[int]]:
    """``mask_t (K, N)`` bool → (offset ids, row ids, counts per offset), offset-major."""
    nz = mask_t.nonzero()
    counts = mask_t.sum(dim=1).tolist()
    return nz[:, 0], nz[:, 1], counts


def build_subm_map(
    indices: torch.Tensor,
    spatial_shape: Sequence[int],
    ksize: Sequence[int],
    dilation: Sequence[int],
) -> KernelMap:
    """Submanifold kernel map of ``indices (N, 1 + D)`` (odd kernel sizes only).

    Offsets ``k`` and ``K - 1 - k`` are mirror images, so only the first half is searched:
    pair ``(i -> o)`` at offset ``k`` gives pair ``(o -> i)`` at offset ``K - 1 - k``.
    """
    if any(k % 2 == 0 for k in ksize):
        raise SparseTensorError(f"submanifold conv needs odd kernel sizes, got {list(ksize)}")
    shape = [int(s) for s in spatial_shape]
    device = indices.device
    volume = 1
    for k in ksize:
        volume *= k
    centre = volume // 2
    pairs: list[tuple[int, torch.Tensor, torch.Tensor]] = []
    n = indices.shape[0]
    if centre > 0 and n > 0:
        sorted_keys, order = _sorted_keys(indices, shape)
        offsets = kernel_offsets(ksize, device)[:centre]
        half = torch.tensor([k // 2 for k in ksize], device=device)
        dil = torch.tensor(list(dilation), device=device)
        deltas = (offsets - half) * dil  # (c, D)
        idx = indices.long()
        nb = idx[:, None, 1:] + deltas[None]  # (N, c, D)
        bound = torch.tensor(shape, device=device)
        valid = ((nb >= 0) & (nb < bound)).all(dim=-1)  # (N, c)
        queries = linearize(idx[:, None, 0], nb, shape)
        pos = torch.searchsorted(sorted_keys, queries).clamp_(max=n - 1)
        found = valid & (sorted_keys[pos] == queries)
        neighbour = order[pos]  # (N, c): input row at offset k of output row
        k_ids, out_rows, counts = _split_by_offset(found.T)
        in_rows = neighbour[out_rows, k_ids]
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
    """Regular (strided) kernel map of ``indices (N, 1 + D)``; output sites sorted by key."""
    shape = [int(s) for s in spatial_shape]
    out_shape = conv_output_shape(shape, ksize, stride, padding, dilation)
    device = indices.device
    idx = indices.long()
    offsets = kernel_offsets(ksize, device) * torch.tensor(list(dilation), device=device)
    pad = torch.tensor(list(padding), device=device)
    st = torch.tensor(list(stride), device=device)
    t = idx[:, None, 1:] + pad - offsets[None]  # (N, K, D): o * s
    o = torch.div(t, st, rounding_mode="floor")
    out_bound = torch.tensor(out_shape, device=device)
    valid = ((o * st == t) & (o >= 0) & (o < out_bound)).all(dim=-1)  # (N, K)
    k_ids, in_rows, counts = _split_by_offset(valid.T)
    out_keys = linearize(idx[in_rows, 0], o[in_rows, k_ids], out_shape)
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
