"""Final score combinations, and that the model applies the configured one."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from cod_core.fusion.scoring import combine_scores

from .conftest import fixed_cod, gt_detections


def test_combinations() -> None:
    lidar, image = torch.tensor([0.81, 0.25, 1.0]), torch.tensor([0.25, 0.81, 0.0])
    torch.testing.assert_close(
        combine_scores(lidar, image, "geometric_mean"), torch.tensor([0.45, 0.45, 0.0])
    )
    torch.testing.assert_close(combine_scores(lidar, image, "image"), image)
    torch.testing.assert_close(combine_scores(lidar, image, "lidar"), lidar)
    with pytest.raises(ValueError, match="geometric_mean"):
        combine_scores(lidar, image, "max")


def test_model_reports_the_configured_score(toy_batch) -> None:
    model, detector = fixed_cod()
    detector.detections = gt_detections(toy_batch, score=0.64)
    model.eval()
    results = {}
    for mode in ("image", "lidar", "geometric_mean"):
        model.fusion = dataclasses.replace(model.fusion, score=mode)
        with torch.no_grad():
            results[mode] = model(toy_batch).detections[0]
    ids = results["image"].ids
    torch.testing.assert_close(results["lidar"].scores, detector.detections[0].scores[ids])
    torch.testing.assert_close(
        results["geometric_mean"].scores,
        (results["lidar"].scores * results["image"].scores).sqrt(),
    )
