"""Pure-torch sparse convolution against spconv's CPU forward, gradcheck, API behaviour."""

from __future__ import annotations

import importlib
import os

import pytest
import torch
from torch import nn

import cod_detectors.ops.sparse as cs

if os.environ.get("COD_REQUIRE_SPCONV") == "1":  # CI (nox sets it): a missing spconv fails
    spconv = importlib.import_module("spconv.pytorch")
else:
    spconv = pytest.importorskip("spconv.pytorch", reason="spconv is not importable")


def random_sites(n: int, shape: list[int], batch: int, seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    cols = [torch.randint(0, batch, (n,), generator=gen)]
    cols += [torch.randint(0, s, (n,), generator=gen) for s in shape]
    return torch.unique(torch.stack(cols, 1), dim=0).to(torch.int32)


def canonical(indices: torch.Tensor, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Rows sorted lexicographically by ``[batch, *coords]``."""
    key = torch.zeros(indices.shape[0], dtype=torch.int64)
    for col in range(indices.shape[1]):
        key = key * 100_000 + indices[:, col].long()
    order = torch.argsort(key)
    return indices[order], features[order]


def assert_same_output(ours: cs.SparseConvTensor, theirs) -> None:
    assert ours.spatial_shape == [int(s) for s in theirs.spatial_shape]
    io, fo = canonical(ours.indices, ours.features)
    it, ft = canonical(theirs.indices, theirs.features)
    assert io.shape == it.shape, f"{io.shape[0]} output sites, spconv has {it.shape[0]}"
    assert torch.equal(io, it)
    assert (fo - ft).abs().max().item() <= 1e-4


@pytest.fixture(autouse=True)
def single_thread():
    """spconv 2.3.8's CPU scatter-add races with more than one thread (repeated calls on the
    same input differ by ~0.1), so every comparison runs spconv on one thread."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def copy_params(ours: nn.Module, theirs: nn.Module) -> None:
    with torch.no_grad():
        weight = cs.weight_to_spconv(ours.weight)
        if getattr(theirs, "conv1x1", False):
            # spconv's 1x1 path reads its KRSC (out, 1.., in) weight memory as (in, out)
            out_channels, in_channels = weight.shape[0], weight.shape[-1]
            weight = weight.reshape(out_channels, in_channels).t().reshape(weight.shape)
        theirs.weight.copy_(weight)
        if ours.bias is not None:
            theirs.bias.copy_(ours.bias)


SHAPES = {2: [37, 29], 3: [11, 24, 19]}
CLASSES = {
    (2, "subm"): (cs.SubMConv2d, "SubMConv2d"),
    (3, "subm"): (cs.SubMConv3d, "SubMConv3d"),
    (2, "regular"): (cs.SparseConv2d, "SparseConv2d"),
    (3, "regular"): (cs.SparseConv3d, "SparseConv3d"),
    (2, "inverse"): (cs.SparseInverseConv2d, "SparseInverseConv2d"),
    (3, "inverse"): (cs.SparseInverseConv3d, "SparseInverseConv3d"),
}

SUBM_CASES = [
    dict(kernel_size=3),
    dict(kernel_size=3, padding=1, bias=False),
    dict(kernel_size=3, dilation=2),
    dict(kernel_size=5),
    dict(kernel_size=1),
]
REGULAR_CASES = [
    dict(kernel_size=3, stride=1),
    dict(kernel_size=3, stride=1, padding=1),
    dict(kernel_size=3, stride=2),
    dict(kernel_size=3, stride=2, padding=1, bias=False),
    dict(kernel_size=2, stride=2),
    dict(kernel_size=3, stride=1, padding=2, dilation=2),
    dict(kernel_size=3, stride=2, padding=1, dilation=2),
    dict(kernel_size="anisotropic", stride="anisotropic"),
]


def _resolve(kw: dict, ndim: int) -> dict:
    kw = dict(kw)
    if kw.get("kernel_size") == "anisotropic":
        kw["kernel_size"] = [3, 1, 1][-ndim:] if ndim == 3 else [3, 1]
        kw["stride"] = [2, 1, 1] if ndim == 3 else [2, 1]
        kw["padding"] = [0, 1, 1] if ndim == 3 else [0, 1]
    return kw


def make_input(ndim: int, channels: int, seed: int):
    shape = SHAPES[ndim]
    indices = random_sites(400, shape, 2, seed)
    features = torch.randn(
        indices.shape[0], channels, generator=torch.Generator().manual_seed(seed)
    )
    ours = cs.SparseConvTensor(features, indices, shape, 2)
    theirs = spconv.SparseConvTensor(features, indices, shape, 2)
    return ours, theirs


@pytest.mark.parametrize("ndim", [2, 3])
@pytest.mark.parametrize("case", range(len(SUBM_CASES)))
def test_subm_matches_spconv(ndim: int, case: int) -> None:
    kw = SUBM_CASES[case]
    torch.manual_seed(case)
    ours_cls, name = CLASSES[(ndim, "subm")]
    ours = ours_cls(4, 6, backend="torch", **kw)
    theirs = getattr(spconv, name)(4, 6, **kw)
    copy_params(ours, theirs)
    x_ours, x_theirs = make_input(ndim, 4, seed=10 + case)
    out = ours(x_ours)
    assert torch.equal(out.indices, x_ours.indices)
    assert_same_output(out, theirs(x_theirs))


@pytest.mark.parametrize("ndim", [2, 3])
@pytest.mark.parametrize("case", range(len(REGULAR_CASES)))
def test_regular_and_inverse_match_spconv(ndim: int, case: int) -> None:
    kw = _resolve(REGULAR_CASES[case], ndim)
    torch.manual_seed(case)
    conv_cls, conv_name = CLASSES[(ndim, "regular")]
    inv_cls, inv_name = CLASSES[(ndim, "inverse")]
    ours = conv_cls(4, 6, indice_key="down", backend="torch", **kw)
    theirs = getattr(spconv, conv_name)(4, 6, indice_key="down", **kw)
    copy_params(ours, theirs)
    x_ours, x_theirs = make_input(ndim, 4, seed=20 + case)
    y_ours, y_theirs = ours(x_ours), theirs(x_theirs)
    assert_same_output(y_ours, y_theirs)

    # Inverse conv: same new features on both sides, each in its own site order.
    inv_ours = inv_cls(6, 5, kw["kernel_size"], indice_key="down", backend="torch")
    inv_theirs = getattr(spconv, inv_name)(6, 5, kw["kernel_size"], indice_key="down")
    copy_params(inv_ours, inv_theirs)
    g = torch.randn(y_ours.features.shape[0], 6)
    row_of = {tuple(r): i for i, r in enumerate(y_theirs.indices.tolist())}
    perm = torch.tensor([row_of[tuple(r)] for r in y_ours.indices.tolist()], dtype=torch.long)
    g_theirs = torch.empty_like(g)
    g_theirs[perm] = g
    z_ours = inv_ours(y_ours.replace_feature(g))
    z_theirs = inv_theirs(y_theirs.replace_feature(g_theirs))
    assert z_ours.spatial_shape == x_ours.spatial_shape
    assert torch.equal(z_ours.indices, x_ours.indices)
    assert_same_output(z_ours, z_theirs)


def test_second_style_stack_matches_spconv() -> None:
    """A SECOND-like stack with shared indice keys, BN and ReLU, on both implementations."""
    torch.manual_seed(0)

    def build(lib):
        return lib.SparseSequential(
            lib.SubMConv3d(4, 8, 3, padding=1, bias=False, indice_key="subm1"),
            nn.BatchNorm1d(8),
            nn.ReLU(),
            lib.SubMConv3d(8, 8, 3, padding=1, bias=False, indice_key="subm1"),
            lib.SparseConv3d(8, 16, 3, stride=2, padding=1, bias=False, indice_key="spconv2"),
            nn.BatchNorm1d(16),
            nn.ReLU(),
            lib.SubMConv3d(16, 16, 3, padding=1, bias=False, indice_key="subm2"),
            lib.SubMConv3d(16, 16, 3, padding=1, bias=False, indice_key="subm2"),
            lib.SparseConv3d(16, 16, (3, 1, 1), stride=(2, 1, 1), bias=False),
        )

    ours, theirs = build(cs), build(spconv)
    theirs.load_state_dict(ours.state_dict())
    ours.eval()
    theirs.eval()
    x_ours, x_theirs = make_input(3, 4, seed=3)
    y_ours = ours(x_ours)
    assert set(y_ours.indice_dict) == {"subm1", "spconv2", "subm2"}
    assert_same_output(y_ours, theirs(x_theirs))


def test_spconv_backend_wrapper_matches_torch_backend() -> None:
    torch.manual_seed(1)
    net_torch = cs.SparseSequential(
        cs.SubMConv3d(4, 8, 3, indice_key="s1", backend="torch"),
        nn.ReLU(),
        cs.SubMConv3d(8, 8, 1, backend="torch"),
        cs.SparseConv3d(8, 8, 3, stride=2, padding=1, indice_key="d1", backend="torch"),
        cs.SparseInverseConv3d(8, 4, 3, indice_key="d1", backend="torch"),
    )
    net_spconv = cs.SparseSequential(
        cs.SubMConv3d(4, 8, 3, indice_key="s1", backend="spconv"),
        nn.ReLU(),
        cs.SubMConv3d(8, 8, 1, backend="spconv"),
        cs.SparseConv3d(8, 8, 3, stride=2, padding=1, indice_key="d1", backend="spconv"),
        cs.SparseInverseConv3d(8, 4, 3, indice_key="d1", backend="spconv"),
    )
    net_spconv.load_state_dict(net_torch.state_dict())
    assert set(net_spconv.state_dict()) == set(net_torch.state_dict())
    x, _ = make_input(3, 4, seed=5)
    y_torch, y_spconv = net_torch(x), net_spconv(x)
    assert isinstance(y_spconv, cs.SparseConvTensor)
    assert torch.equal(y_torch.indices, x.indices) and torch.equal(y_spconv.indices, x.indices)
    assert (y_torch.features - y_spconv.features).abs().max().item() <= 1e-4
    # a key holding the other backend's map is refused
    with pytest.raises(cs.SparseBackendError, match="one sparse backend"):
        cs.SubMConv3d(4, 4, 3, indice_key="s1", backend="torch")(y_spconv)


def test_a_tensor_without_sites_runs_on_torch_under_the_spconv_backend() -> None:
    """spconv's regular conv refuses an empty tensor (a batch without points), so such a
    forward runs on our backend, which gives the empty output."""
    empty = cs.SparseConvTensor(torch.zeros(0, 4), torch.zeros(0, 4, dtype=torch.int32),
                                [6, 8, 8], 2)  # fmt: skip
    assert cs.resolve_backend("spconv", empty.features) == "torch"
    assert cs.resolve_backend("auto", empty.features) == "torch"
    with pytest.raises(ValueError, match="empty"):  # what spconv itself does with it
        theirs = spconv.SparseConv3d(4, 8, 3, stride=2, padding=1)
        theirs(spconv.SparseConvTensor(empty.features, empty.indices, [6, 8, 8], 2))
    net = cs.SparseSequential(
        cs.SubMConv3d(4, 8, 3, indice_key="s1", backend="spconv"),
        cs.SparseConv3d(8, 8, 3, stride=2, padding=1, indice_key="d1", backend="spconv"),
        nn.BatchNorm1d(8),
        cs.SparseInverseConv3d(8, 4, 3, indice_key="d1", backend="spconv"),
    )
    out = net(empty)
    assert out.features.shape == (0, 4) and out.indices.shape == (0, 4)
    assert out.dense().shape == (2, 4, 6, 8, 8) and not out.dense().any()


def test_auto_backend_is_torch_on_cpu() -> None:
    features = torch.zeros(3, 2)
    assert cs.resolve_backend("auto", features) == "torch"
    assert cs.resolve_backend("torch", features) == "torch"
    assert cs.resolve_backend("spconv", features) == "spconv"
    previous = cs.get_backend()
    try:
        cs.set_backend("torch")
        assert cs.resolve_backend(None, features) == "torch"
    finally:
        cs.set_backend(previous)
    with pytest.raises(cs.SparseBackendError, match="must be one of"):
        cs.set_backend("cuda")


def _double_input(ndim: int, channels: int, seed: int) -> cs.SparseConvTensor:
    shape = [5, 6, 4][:ndim] if ndim == 3 else [7, 6]
    indices = random_sites(40, shape, 2, seed)
    gen = torch.Generator().manual_seed(seed)
    features = torch.randn(indices.shape[0], channels, dtype=torch.float64, generator=gen)
    return cs.SparseConvTensor(features, indices, shape, 2)


@pytest.mark.parametrize(
    ("ndim", "kind", "kwargs"),
    [
        (3, "subm", dict(kernel_size=3)),
        (2, "subm", dict(kernel_size=3, dilation=2)),
        (3, "regular", dict(kernel_size=3, stride=2, padding=1)),
        (2, "regular", dict(kernel_size=2, stride=1)),
        (3, "regular", dict(kernel_size=(3, 1, 1), stride=(2, 1, 1), padding=(0, 1, 1))),
    ],
)
def test_gradcheck_torch_backend(ndim: int, kind: str, kwargs: dict) -> None:
    torch.manual_seed(0)
    conv = CLASSES[(ndim, kind)][0](3, 2, backend="torch", **kwargs).double()
    x = _double_input(ndim, 3, seed=1)
    feats = x.features.clone().requires_grad_(True)
    w = conv.weight.detach().clone().requires_grad_(True)
    b = conv.bias.detach().clone().requires_grad_(True)
    kernel_map = _kernel_map(conv, x)
    assert kernel_map.pairs, "the test input must have neighbours"
    # functional form so that gradcheck differentiates features, weight and bias together
    assert torch.autograd.gradcheck(
        lambda f, w, b: cs.conv_features(f, w, b, kernel_map), (feats, w, b)
    )
    # and the module path (kernel map built inside) for the features
    assert torch.autograd.gradcheck(lambda f: conv(x.replace_feature(f)).features, (feats,))


def _kernel_map(conv, x: cs.SparseConvTensor) -> cs.KernelMap:
    if isinstance(conv, (cs.SubMConv2d, cs.SubMConv3d)):
        return cs.build_subm_map(x.indices, x.spatial_shape, conv.kernel_size, conv.dilation)
    return cs.build_regular_map(
        x.indices, x.spatial_shape, conv.kernel_size, conv.stride, conv.padding, conv.dilation
    )


def test_gradcheck_inverse_conv() -> None:
    torch.manual_seed(0)
    down = cs.SparseConv3d(3, 2, 3, stride=2, padding=1, indice_key="k").double()
    up = cs.SparseInverseConv3d(2, 3, 3, indice_key="k").double()
    x = _double_input(3, 3, seed=2)
    y = down(x)
    g = y.features.detach().clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda f: up(y.replace_feature(f)).features, (g,))


def test_backward_reaches_weights_through_a_network() -> None:
    torch.manual_seed(0)
    net = cs.SparseSequential(
        cs.SubMConv3d(3, 4, 3, indice_key="a"),
        nn.BatchNorm1d(4),
        nn.ReLU(),
        cs.SubMConv3d(4, 4, 3, indice_key="a"),
        cs.SparseConv3d(4, 4, 3, stride=2),
        cs.ToDense(),
    ).double()
    x = _double_input(3, 3, seed=4)
    dense = net(x)
    # grid [5, 6, 4], kernel 3, stride 2, no padding: (S - 3) // 2 + 1 per axis
    assert dense.shape == (2, 4, 2, 2, 1)
    dense.sum().backward()
    for p in net.parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all()
    assert net[0].weight.grad.abs().sum() > 0


def test_shared_indice_key_reuses_the_map() -> None:
    x, _ = make_input(3, 4, seed=6)
    first = cs.SubMConv3d(4, 4, 3, indice_key="k")
    second = cs.SubMConv3d(4, 4, 3, indice_key="k")
    y = first(x)
    z = second(y)
    assert z.indice_dict["k"] is y.indice_dict["k"]
    assert "k" not in x.indice_dict  # the input tensor is not mutated
    with pytest.raises(cs.SparseTensorError, match="only submanifold"):
        cs.SparseConv3d(4, 4, 3, indice_key="k")(z)


@pytest.mark.filterwarnings("ignore:Using a non-tuple sequence:UserWarning")
def test_dense_matches_scatter() -> None:
    x, theirs = make_input(3, 4, seed=7)
    dense = x.dense()
    assert dense.shape == (2, 4, *SHAPES[3])
    assert torch.equal(dense, theirs.dense())
    idx = x.indices.long()
    assert torch.equal(dense[idx[:, 0], :, idx[:, 1], idx[:, 2], idx[:, 3]], x.features)
    assert torch.equal(x.dense(channels_first=False).permute(0, 4, 1, 2, 3), dense)


def test_empty_tensor_through_a_network() -> None:
    net = cs.SparseSequential(
        cs.SubMConv3d(4, 8, 3, indice_key="s"),
        nn.BatchNorm1d(8),
        nn.ReLU(),
        cs.SparseConv3d(8, 8, 3, stride=2, padding=1, indice_key="d"),
        cs.SparseInverseConv3d(8, 8, 3, indice_key="d"),
    )
    net.train()
    x = cs.SparseConvTensor(torch.zeros(0, 4), torch.zeros(0, 4, dtype=torch.int32), [8, 8, 8], 1)
    y = net(x)
    assert y.features.shape == (0, 8) and y.indices.shape == (0, 4)
    assert net[3](net[0](x)).spatial_shape == [4, 4, 4]


def test_weight_layout_round_trip() -> None:
    w = torch.randn(6, 3, 5, 7, 4)  # KRSC (out, kD, kH, kW, in)
    for layout in ("KRSC", "RSKC", "RSCK"):
        assert torch.equal(cs.weight_from_spconv(cs.weight_to_spconv(w, layout), layout), w)
    assert cs.weight_to_spconv(w, "RSKC").shape == (3, 5, 7, 6, 4)
    assert cs.weight_to_spconv(w, "RSCK").shape == (3, 5, 7, 4, 6)
    conv = cs.SubMConv3d(4, 6, (3, 5, 7))
    assert conv.weight.shape == spconv.SubMConv3d(4, 6, (3, 5, 7)).weight.shape


def test_bad_input_is_a_clear_error() -> None:
    indices = torch.tensor([[0, 1, 1, 1], [0, 1, 1, 1]], dtype=torch.int32)
    with pytest.raises(cs.SparseTensorError, match="duplicate"):
        cs.SubMConv3d(2, 2, 3)(cs.SparseConvTensor(torch.zeros(2, 2), indices, [4, 4, 4], 1))
    with pytest.raises(cs.SparseTensorError, match="input channels"):
        cs.SubMConv3d(3, 2, 3)(cs.SparseConvTensor(torch.zeros(2, 2), indices, [4, 4, 4], 1))
    with pytest.raises(cs.SparseTensorError, match="indices must be"):
        cs.SparseConvTensor(torch.zeros(2, 2), indices[:, :3], [4, 4, 4], 1)
    with pytest.raises(cs.SparseTensorError, match="feature rows"):
        cs.SparseConvTensor(torch.zeros(3, 2), indices, [4, 4, 4], 1)
    with pytest.raises(cs.SparseTensorError, match="odd kernel"):
        cs.SubMConv3d(2, 2, 2)
    with pytest.raises(cs.SparseTensorError, match="to invert"):
        x = cs.SparseConvTensor(torch.zeros(1, 2), indices[:1], [4, 4, 4], 1)
        cs.SparseInverseConv3d(2, 2, 3, indice_key="missing")(x)
    with pytest.raises(cs.SparseTensorError, match="too small"):
        x = cs.SparseConvTensor(torch.zeros(1, 2), indices[:1], [4, 4, 4], 1)
        cs.SparseConv3d(2, 2, 7)(x)


def test_nested_sparse_sequential_passes_the_tensor() -> None:
    torch.manual_seed(0)
    inner = cs.SparseSequential(cs.SubMConv3d(4, 4, 3, bias=False), nn.ReLU())
    outer = cs.SparseSequential(inner, cs.SubMConv3d(4, 2, 3))
    x, _ = make_input(3, 4, seed=8)
    y = outer(x)
    expected = outer[1](x.replace_feature(torch.relu(inner[0](x).features)))
    assert torch.equal(y.features, expected.features)


@pytest.mark.parametrize(
    ("cls", "kwargs", "dense_kwargs"),
    [
        (cs.SubMConv3d, dict(kernel_size=3), dict(padding=1)),
        (cs.SparseConv3d, dict(kernel_size=3, stride=2, padding=1), dict(stride=2, padding=1)),
        (cs.SparseConv2d, dict(kernel_size=3, stride=1, dilation=2), dict(dilation=2)),
    ],
)
def test_fully_active_grid_equals_dense_conv_and_its_gradients(cls, kwargs, dense_kwargs) -> None:
    """On a grid with every site active, the sparse conv is the dense conv (values and grads)."""
    torch.manual_seed(0)
    ndim = cls.ndim
    shape = [5, 6, 7][:ndim] if ndim == 3 else [8, 9]
    grids = torch.meshgrid(*[torch.arange(s) for s in shape], indexing="ij")
    coords = torch.stack([g.reshape(-1) for g in grids], 1)
    indices = torch.cat([torch.zeros_like(coords[:, :1]), coords], 1).to(torch.int32)
    features = torch.randn(indices.shape[0], 3, dtype=torch.float64, requires_grad=True)
    conv = cls(3, 4, backend="torch", **kwargs).double()
    out = conv(cs.SparseConvTensor(features, indices, shape, 1))
    dense_in = features.t().reshape(1, 3, *shape)
    # KRSC (out, *k, in) -> torch's (out, in, *k)
    weight = conv.weight.permute(0, ndim + 1, *range(1, ndim + 1))
    conv_fn = torch.nn.functional.conv3d if ndim == 3 else torch.nn.functional.conv2d
    expected = conv_fn(dense_in, weight, conv.bias, **dense_kwargs)
    assert list(expected.shape[2:]) == out.spatial_shape
    assert out.features.shape[0] == expected[0, 0].numel()  # every output site is active
    torch.testing.assert_close(out.dense(), expected)
    grad = torch.randn_like(expected)
    got = torch.autograd.grad(out.dense(), (features, conv.weight, conv.bias), grad)
    want = torch.autograd.grad(expected, (features, conv.weight, conv.bias), grad)
    for g, w in zip(got, want):
        torch.testing.assert_close(g, w)


def test_sites_outside_the_grid_are_a_clear_error() -> None:
    indices = torch.tensor([[0, 1, 1, 4]], dtype=torch.int32)
    x = cs.SparseConvTensor(torch.zeros(1, 2), indices, [4, 4, 4], 1)
    with pytest.raises(cs.SparseTensorError, match="outside the grid"):
        cs.SubMConv3d(2, 2, 3)(x)
    with pytest.raises(cs.SparseTensorError, match="outside the grid"):
        cs.SparseConv3d(2, 2, 3)(x.replace_feature(torch.zeros(1, 2)))
    negative = cs.SparseConvTensor(torch.zeros(1, 2), -indices, [4, 4, 4], 1)
    with pytest.raises(cs.SparseTensorError, match="outside the grid"):
        cs.SparseConv3d(2, 2, 3)(negative)
