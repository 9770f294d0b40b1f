"""The pure-torch sparse convolution under ``torch.autocast('cpu', dtype=torch.bfloat16)``:
forward and backward run (they used to fail: ``index_add_`` dtype mismatch forward, ``mm``
dtype error backward) and agree with float32 within bfloat16 tolerance; without autocast the
result is bit-identical to the float32 path."""

from __future__ import annotations

import pytest
import torch
from torch import nn

import cod_detectors.ops.sparse as cs
from cod_detectors.models.backbone3d import VoxelBackBone8x
from cod_detectors.models.sparse_backbone2d import PillarSparseBackbone2d

#: relative error (by norm) allowed between a bfloat16 run and the float32 one
BF16_TOLERANCE = 3e-2


def relative_error(value: torch.Tensor, reference: torch.Tensor) -> float:
    value, reference = value.detach().float(), reference.detach()
    return float((value - reference).norm() / reference.norm().clamp(min=1e-12))


def random_sites(n: int, shape: list[int], batch: int, seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    cols = [torch.randint(0, batch, (n,), generator=gen)]
    cols += [torch.randint(0, s, (n,), generator=gen) for s in shape]
    return torch.unique(torch.stack(cols, 1), dim=0).to(torch.int32)


class Chain(nn.Module):
    """Submanifold → strided regular → submanifold → inverse conv, with a bias."""

    def __init__(self) -> None:
        super().__init__()
        self.net = cs.SparseSequential(
            cs.SubMConv3d(4, 8, 3, indice_key="s1", bias=True),
            cs.SparseConv3d(8, 16, 3, stride=2, padding=1, indice_key="down"),
            cs.SubMConv3d(16, 16, 3, indice_key="s2"),
            cs.SparseInverseConv3d(16, 8, 3, indice_key="down", bias=True),
        )

    def forward(self, x: cs.SparseConvTensor) -> cs.SparseConvTensor:
        return self.net(x)


def run(model: nn.Module, features: torch.Tensor, indices: torch.Tensor, autocast: bool):
    """Output features and the gradients of a fixed projection of them."""
    model.zero_grad()
    feats = features.clone().requires_grad_(True)
    x = cs.SparseConvTensor(feats, indices, [12, 16, 16], 2)
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
        out = model(x).features
        projection = torch.linspace(-1, 1, out.numel()).reshape(out.shape)
        loss = (out.float() * projection).sum()
    loss.backward()
    grads = {name: p.grad.clone() for name, p in model.named_parameters()}
    return out, feats.grad, grads


def test_sparse_conv_forward_backward_under_bf16_autocast() -> None:
    torch.manual_seed(0)
    model = Chain()
    indices = random_sites(600, [12, 16, 16], 2, seed=1)
    features = torch.randn(indices.shape[0], 4)
    out32, gx32, gw32 = run(model, features, indices, autocast=False)
    out16, gx16, gw16 = run(model, features, indices, autocast=True)
    assert out32.dtype == torch.float32 and out16.dtype == torch.bfloat16
    assert gx16.dtype == torch.float32  # gradients in the dtypes of the leaves
    assert all(gw16[n].dtype == torch.float32 for n in gw16)
    assert relative_error(out16, out32) < BF16_TOLERANCE
    assert relative_error(gx16, gx32) < BF16_TOLERANCE
    for name in gw32:
        assert relative_error(gw16[name], gw32[name]) < BF16_TOLERANCE, name
    # the bfloat16 run is not the float32 one in disguise
    assert not torch.equal(out16.float(), out32)


def test_bf16_features_without_autocast_and_fp32_path_unchanged() -> None:
    torch.manual_seed(2)
    conv = cs.SubMConv3d(4, 6, 3, indice_key="a", bias=False)
    indices = random_sites(300, [8, 8, 8], 1, seed=3)
    features = torch.randn(indices.shape[0], 4)
    x = cs.SparseConvTensor(features, indices, [8, 8, 8], 1)
    kernel_map = cs.build_subm_map(indices, [8, 8, 8], [3, 3, 3], [1, 1, 1])
    out = conv(x).features
    # the float32 path: one mm per offset summed in float32, exactly as written out here
    mats = cs.functional.offset_matrices(conv.weight.detach())
    expected = features @ mats[kernel_map.identity_offset]
    for k, rows_in, rows_out in kernel_map.pairs:
        expected = expected.index_add(0, rows_out, features[rows_in] @ mats[k])
    assert torch.equal(out.detach(), expected)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = conv(x).features
    assert low.dtype == torch.bfloat16 and relative_error(low, out.detach()) < BF16_TOLERANCE


@pytest.mark.parametrize("backbone", ["second", "pillarnet"])
def test_sparse_backbones_train_under_bf16_autocast(backbone: str) -> None:
    torch.manual_seed(4)
    if backbone == "second":
        net = VoxelBackBone8x(
            input_channels=4, grid_size=[32, 32, 24], channels=[8, 16, 16, 16], out_channels=16
        )
        indices = random_sites(500, [24, 32, 32], 2, seed=5)
    else:
        net = PillarSparseBackbone2d(
            in_channels=4, grid_size=(32, 32), channels=(8, 8, 16, 16), dense_channels=16
        )
        indices = random_sites(500, [32, 32], 2, seed=5)
    features = torch.randn(indices.shape[0], 4)
    # training mode: the whole backbone (sparse convs, BatchNorm, densify) runs and back-propagates
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = net(features, indices, 2)
        out = out.dense() if backbone == "second" else out[1]
    out.float().square().mean().backward()
    assert all(torch.isfinite(p.grad).all() for p in net.parameters() if p.grad is not None)
    # eval mode (BatchNorm an affine map, so gradients do not cancel): bfloat16 ≈ float32
    net.eval()
    outputs = []
    for autocast in (False, True):
        net.zero_grad()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
            if backbone == "second":
                out = net(features, indices, 2).dense()
            else:
                out = torch.cat([t.flatten() for t in net(features, indices, 2)])
            loss = out.float().square().mean()
        loss.backward()
        grads = torch.cat([p.grad.flatten() for p in net.parameters() if p.grad is not None])
        outputs.append((out.detach().float(), grads))
    (out32, g32), (out16, g16) = outputs
    assert relative_error(out16, out32) < BF16_TOLERANCE
    assert relative_error(g16, g32) < BF16_TOLERANCE
