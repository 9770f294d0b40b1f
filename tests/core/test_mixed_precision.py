"""The float32 region of mixed-precision training (:mod:`cod_core.mixed_precision`).

CPU autocast stands in for CUDA's here: the region switches off whichever is on, and the
conformance tests of the detectors and of the fusion run every model under it.
"""

from __future__ import annotations

import pytest
import torch

from cod_core.mixed_precision import as_float32, float32_region, float32_tensors


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
def test_the_region_runs_matrix_products_in_float32_and_restores_autocast(dtype) -> None:
    a, b = torch.randn(8, 8), torch.randn(8, 8)
    with torch.autocast("cpu", dtype=dtype):
        assert (a @ b).dtype == dtype  # autocast casts a matrix product
        with float32_region():
            assert not torch.is_autocast_enabled("cpu")
            assert (a @ b).dtype == torch.float32
            assert torch.equal(a @ b, torch.mm(a, b))
        assert torch.is_autocast_enabled("cpu") and (a @ b).dtype == dtype
    assert not torch.is_autocast_enabled("cpu")


def test_the_region_is_a_decorator_and_a_no_op_without_autocast() -> None:
    @float32_region()
    def product(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return a @ b

    a, b = torch.randn(4, 4), torch.randn(4, 4)
    assert torch.equal(product(a, b), a @ b)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert product(a, b).dtype == torch.float32


def test_casts_only_low_precision_tensors() -> None:
    full = torch.randn(3)
    assert as_float32(full) is full  # no copy: a float32 run is unchanged bit for bit
    half = full.to(torch.bfloat16)
    assert as_float32(half).dtype == torch.float32
    assert torch.equal(as_float32(half), half.float())
    index, double = torch.arange(3), full.double()
    assert as_float32(index) is index and as_float32(double) is double
    cast = float32_tensors({"a": half, "b": full, "c": index})
    assert [v.dtype for v in cast.values()] == [torch.float32, torch.float32, torch.int64]
    assert cast["b"] is full
