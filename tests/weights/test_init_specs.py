"""``apply_init_specs``: ``--init image=PATH`` / ``--init lidar=PATH`` into COD, the bare image
detector and a bare 3D detector; ``merge_model_overrides`` for the run config."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from cod_core.fusion import (
    build_consistency_detector,
    build_image_detector,
    consistency_detector_from_config,
)
from cod_core.plugins import get_detector
from cod_core.weights import WeightsError, apply_init_specs, merge_model_overrides, parse_init_spec

KITTI_CLASSES = ("Car", "Pedestrian", "Cyclist")


@pytest.fixture(scope="module")
def files(tmp_path_factory, random_upstream_state) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("upstream")
    paths = {
        "coco": root / "rtdetr_r18vd_dec3_6x_coco_from_paddle.pth",
        "second": root / "second_7862.pth",
        "second_v1": root / "second_spconv1.pth",
    }
    torch.save({"ema": {"module": random_upstream_state("rtdetr_r18vd_coco")}}, paths["coco"])
    torch.save({"model_state": random_upstream_state("openpcdet_second_kitti")}, paths["second"])
    state_v1 = random_upstream_state("openpcdet_second_kitti", layout="spconv1")
    torch.save({"model_state": state_v1}, paths["second_v1"])
    return paths


def test_parse_init_spec() -> None:
    spec = parse_init_spec("lidar:spconv1=/data/second 7862.pth")
    assert (spec.role, spec.path, spec.spconv_layout) == (
        "lidar",
        "/data/second 7862.pth",
        "spconv1",
    )
    assert parse_init_spec("image=a=b.pth").path == "a=b.pth"
    for bad, match in (
        ("image", "expected image=PATH"),
        ("image=", "expected image=PATH"),
        ("radar=x.pth", "unknown role 'radar'"),
        ("lidar:spconv3=x.pth", "unknown spconv layout"),
        ("image:spconv1=x.pth", "lidar= only"),
    ):
        with pytest.raises(WeightsError, match=match):
            parse_init_spec(bad)


def test_cod_gets_both_branches_and_a_config_that_rebuilds_it(files) -> None:
    model = build_consistency_detector(detector="second", preset="kitti", class_names=KITTI_CLASSES)
    image, lidar = apply_init_specs(model, [f"image={files['coco']}", f"lidar={files['second']}"])
    assert (image.target, lidar.target) == ("image_head", "detector3d")
    assert image.complete and lidar.complete
    assert image.class_counts == (80, 3) and len(image.reinitialized) == 9
    saved = torch.load(files["second"], weights_only=True)["model_state"]
    torch.testing.assert_close(
        model.detector3d.state_dict()["backbone_3d.conv3.1.0.weight"],
        saved["backbone_3d.conv3.1.0.weight"],
    )
    overrides = merge_model_overrides({"negatives": True}, [image, lidar])
    assert overrides == {
        "negatives": True,
        "rtdetr": {
            "encoder": {"pos_embed_row_first": True},
            "decoder": {"topk_invalid_anchors": True},
        },
    }
    assert model.config["rtdetr"] == overrides["rtdetr"]
    rebuilt = consistency_detector_from_config(model.config)
    assert rebuilt.image_head.encoder.pos_embed_row_first
    assert rebuilt.image_head.decoder.query_selection.topk_invalid_anchors
    fresh = build_consistency_detector(
        detector="second", preset="kitti", class_names=KITTI_CLASSES, **overrides
    )
    assert fresh.image_head.decoder.query_selection.topk_invalid_anchors


def test_bare_detectors_and_roles_they_lack(files) -> None:
    detector = get_detector("second").build("kitti", class_names=KITTI_CLASSES)
    (report,) = apply_init_specs(detector, [f"lidar:spconv1={files['second_v1']}"])
    assert report.complete and report.target == "second" and report.model_overrides == {}
    with pytest.raises(WeightsError, match="no image branch"):
        apply_init_specs(detector, [f"image={files['coco']}"])
    image = build_image_detector(preset="kitti", class_names=KITTI_CLASSES)
    (report,) = apply_init_specs(image, [f"image={files['coco']}"])
    assert report.target == "model" and report.complete
    assert report.model_overrides["decoder"] == {"topk_invalid_anchors": True}
    with pytest.raises(WeightsError, match="no LiDAR detector"):
        apply_init_specs(image, [f"lidar={files['second']}"])
    with pytest.raises(WeightsError, match="given 2 times"):
        apply_init_specs(detector, [f"lidar={files['second']}", f"lidar={files['second']}"])


def test_wrong_file_for_a_role_is_one_line(files) -> None:
    detector = get_detector("second").build("kitti", class_names=KITTI_CLASSES)
    with pytest.raises(WeightsError) as info:
        apply_init_specs(detector, [f"lidar={files['coco']}"])
    assert str(info.value) == f"{files['coco']}: rtdetr weights (ema.module), not openpcdet"


def test_a_checkpoint_of_which_nothing_loads_is_refused(tmp_path) -> None:
    """An OpenPCDet file whose keys map to nothing of the model. Before, the run trained from
    scratch and said so only in its log (``Loaded 0 of 66 tensors``)."""
    foreign = tmp_path / "foreign.pth"
    torch.save({"model_state": {"vfe.pfn_layers.0.linear.weight": torch.ones(3, 3)}}, foreign)
    detector = get_detector("pointpillars").build("tiny", class_names=KITTI_CLASSES)
    before = {k: v.clone() for k, v in detector.state_dict().items()}
    with pytest.raises(WeightsError, match=r"foreign\.pth: none of the \d+ tensors") as info:
        apply_init_specs(detector, [f"lidar={foreign}"])
    assert "is it a checkpoint of this model?" in str(info.value)
    assert all(torch.equal(v, detector.state_dict()[k]) for k, v in before.items())


def test_a_checkpoint_of_which_only_batchnorm_counters_load_is_refused(
    tmp_path, random_upstream_state
) -> None:
    """OpenPCDet's KITTI PointPillars into the ``tiny`` one: every weight's shape differs and
    only the shapeless ``num_batches_tracked`` counters fit. Before, that counted as loaded
    and the run trained from scratch (a tester's report: ``Loaded 12 of 78 tensors``)."""
    path = tmp_path / "pointpillar_7728.pth"
    torch.save({"model_state": random_upstream_state("openpcdet_pointpillar_kitti")}, path)
    detector = get_detector("pointpillars").build("tiny", class_names=KITTI_CLASSES)
    with pytest.raises(WeightsError, match=r"pointpillar_7728\.pth: none of the \d+ tensors"):
        apply_init_specs(detector, [f"lidar={path}"])
    kitti = get_detector("pointpillars").build("kitti", class_names=KITTI_CLASSES)
    assert len(apply_init_specs(kitti, [f"lidar={path}"])[0].loaded) > 12  # the same file fits


def test_a_checkpoint_holding_nan_is_refused_naming_it(tmp_path, random_upstream_state) -> None:
    state = random_upstream_state("openpcdet_pointpillar_kitti")
    key = next(k for k, v in state.items() if v.is_floating_point() and v.dim() > 1)
    state[key] = torch.full_like(state[key], float("nan"))
    path = tmp_path / "diverged.pth"
    torch.save({"model_state": state}, path)
    kitti = get_detector("pointpillars").build("kitti", class_names=KITTI_CLASSES)
    before = {k: v.clone() for k, v in kitti.state_dict().items()}
    with pytest.raises(WeightsError, match=r"diverged\.pth: NaN or infinity in 1 of its tensors"):
        apply_init_specs(kitti, [f"lidar={path}"])
    assert all(torch.equal(v, kitti.state_dict()[k]) for k, v in before.items())  # none loaded
