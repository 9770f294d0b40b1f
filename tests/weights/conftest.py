"""Fixtures for the upstream-weights tests: random state dicts with upstream names and shapes,
from ``shared/fixtures/upstream_keys`` (no checkpoint is downloaded)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest
import torch


@pytest.fixture(scope="session")
def upstream_keys(shared_dir: Path) -> Callable[[str], dict]:
    """``upstream_keys(name)``: the parsed fixture ``<name>.json``."""

    def read(name: str) -> dict:
        path = shared_dir / "fixtures" / "upstream_keys" / f"{name}.json"
        return json.loads(path.read_text(encoding="utf-8"))

    return read


@pytest.fixture(scope="session")
def random_upstream_state(upstream_keys) -> Callable[..., dict[str, torch.Tensor]]:
    """``random_upstream_state(name, layout="spconv2", seed=0)``: a state dict of random
    tensors with the fixture's keys and shapes, sparse-conv weights in ``layout``
    (``spconv2`` KRSC, ``spconv1`` RSCK, or ``spconv2_native`` RSKC)."""

    def make(name: str, layout: str = "spconv2", seed: int = 0) -> dict[str, torch.Tensor]:
        fixture = upstream_keys(name)
        sparse = fixture["source"].get("sparse_conv_weight_keys", {})
        gen = torch.Generator().manual_seed(seed)
        state = {}
        for key, shape in fixture["keys"].items():
            if key.endswith("num_batches_tracked") or key == "global_step":
                state[key] = torch.randint(1, 1000, shape, generator=gen)
                continue
            value = torch.randn(shape, generator=gen)
            if key in sparse and layout == "spconv1":
                value = torch.randn(sparse[key]["spconv1"], generator=gen)
            elif key in sparse and layout == "spconv2_native":
                d = value.ndim - 2  # KRSC (out, *k, in) -> RSKC (*k, out, in)
                value = value.permute(*range(1, d + 1), 0, d + 1).contiguous()
            state[key] = value
        return state

    return make
