"""COD Batch ⇄ RT-DETR: targets to normalized input cxcywh, detections back to original pixels."""

from __future__ import annotations

import torch

from cod_core.rtdetr import build_postprocessor, build_rtdetr
from cod_core.rtdetr.batch_adapter import detections_to_original_pixels, rtdetr_targets
from cod_core.rtdetr.box_ops import box_cxcywh_to_xyxy
from cod_core.rtdetr.postprocessor import Detections2D as InputPixelDetections
from cod_core.structures import collate
from cod_core.toy_data import toy_frames


def test_targets_round_trip_to_original_pixels() -> None:
    frames = toy_frames(2, seed=4, with_images=True, objects_per_frame=(3, 3))
    frames[0].annotations.labels[0] = -1  # an ignored object is not a target
    batch = collate(frames, image_size=(192, 640))
    targets = rtdetr_targets(batch)
    assert len(targets[0]) <= 2 and len(targets[1]) <= 3
    for index, target in enumerate(targets):
        assert ((target.boxes >= 0) & (target.boxes <= 1)).all()
        xyxy = box_cxcywh_to_xyxy(target.boxes) * torch.tensor([640, 192, 640, 192])
        fake = InputPixelDetections(
            boxes=xyxy,
            scores=torch.ones(len(target)),
            labels=target.labels,
            query_index=torch.arange(len(target)),
        )
        back = detections_to_original_pixels(batch, [fake])[0]
        ann = batch.targets[index]
        keep = ann.labels >= 0
        valid = ann.boxes2d[keep][:, 2] > ann.boxes2d[keep][:, 0]
        torch.testing.assert_close(back.boxes, ann.boxes2d[keep][valid], atol=0.05, rtol=0)


def test_kitti_variant_is_r18_at_kitti_aspect() -> None:
    model = build_rtdetr("kitti", num_classes=3)
    assert tuple(model.input_size) == (192, 640)
    r18 = build_rtdetr("r18", num_classes=3)
    assert sum(p.numel() for p in model.parameters()) == sum(p.numel() for p in r18.parameters())
    assert build_postprocessor("kitti").num_top_queries == 300
