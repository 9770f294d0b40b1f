"""Sparse-convolution weight layouts of spconv versions, and conversion to ours.

Ours (and spconv ≥ 2.2, which OpenPCDet uses today) is KRSC ``(out, *kernel, in)``. An
OpenPCDet checkpoint saved under spconv 1.x holds RSCK ``(*kernel, in, out)``; one saved under
spconv 2.0/2.1 with its native algorithm RSKC ``(*kernel, out, in)``. RSCK and RSKC have the
same shape when ``in == out``, so the layout is an explicit choice:

- ``"spconv2"``: KRSC, no conversion (the layout of the ``upstream_keys`` fixtures);
- ``"spconv1"``: RSCK;
- ``"spconv2_native"``: RSKC;
- ``"auto"``: the one layout that fits every sparse-conv weight of the checkpoint (KRSC when it
  fits); an error when the shapes leave more than one (e.g. every layer has ``in == out``).
"""

from __future__ import annotations

from collections.abc import Mapping

from torch import Tensor

from .report import WeightsError

__all__ = ["SPCONV_LAYOUTS", "resolve_spconv_layout", "to_krsc"]

SPCONV_LAYOUTS = ("spconv2", "spconv1", "spconv2_native", "auto")


def to_krsc(weight: Tensor, layout: str) -> Tensor:
    """``weight`` in ``layout`` (``"spconv2"``, ``"spconv1"``, ``"spconv2_native"``) as KRSC
    ``(out, *kernel, in)``; a tensor of under 3 dimensions is returned as it is."""
    d = weight.ndim - 2  # kernel dimensions
    if layout == "spconv2" or d < 1:
        return weight
    kernel = list(range(d))
    if layout == "spconv1":  # (*kernel, in, out)
        return weight.permute(d + 1, *kernel, d).contiguous()
    if layout == "spconv2_native":  # (*kernel, out, in)
        return weight.permute(d, *kernel, d + 1).contiguous()
    raise ValueError(f"unknown spconv layout {layout!r}; use one of {', '.join(SPCONV_LAYOUTS)}")


def _fits(weight: Tensor, layout: str, shape: tuple[int, ...]) -> bool:
    return weight.ndim == len(shape) and tuple(to_krsc(weight, layout).shape) == shape


def resolve_spconv_layout(
    layout: str, weights: Mapping[str, tuple[Tensor, tuple[int, ...]]], *, path: str
) -> str:
    """The concrete layout for ``layout``; ``weights`` maps each sparse-conv key to
    ``(checkpoint tensor, our KRSC shape)``.

    Raises:
        WeightsError: an unknown layout, or ``"auto"`` with no or more than one fitting layout.
    """
    if layout not in SPCONV_LAYOUTS:
        raise WeightsError(
            f"unknown spconv_layout {layout!r}; use one of {', '.join(SPCONV_LAYOUTS)}", path=path
        )
    if layout != "auto" or not weights:
        return "spconv2" if layout == "auto" else layout
    fitting = [
        name
        for name in SPCONV_LAYOUTS[:-1]
        if all(_fits(w, name, shape) for w, shape in weights.values())
    ]
    if "spconv2" in fitting:
        return "spconv2"
    if len(fitting) == 1:
        return fitting[0]
    reason = "no layout fits" if not fitting else f"{' and '.join(fitting)} both fit"
    raise WeightsError(
        f"cannot tell the sparse-conv weight layout from the shapes ({reason}); pass "
        "spconv_layout='spconv1' (spconv 1.x, RSCK), 'spconv2_native' (RSKC) or 'spconv2' (KRSC)",
        path=path,
    )
