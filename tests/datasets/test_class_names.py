"""Class names are compared ignoring case, as cod-eval and the devkit (``strcasecmp``) do: a
KITTI ``car`` line is a Car to train on and to count, ``dontcare`` a DontCare region (before,
``car`` got IGNORE_LABEL and ``dontcare`` became an object with -1 sizes)."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner

from cod_core.structures import IGNORE_LABEL
from cod_datasets.cli import data
from cod_datasets.dair import DairV2XIDataset
from cod_datasets.kitti import KittiDataset
from cod_datasets.labels import DEFAULT_CLASSES, class_labels, parse_kitti_label_text

CAR = "car 0.00 0 -1.57 100.00 150.00 200.00 250.00 1.50 1.60 3.90 1.00 1.70 20.00 -1.60"
DONTCARE = "dontcare -1 -1 -10 1.0 2.0 30.0 40.0 -1 -1 -1 -1000 -1000 -1000 -10"


def test_lower_case_types_read_as_kitti_spells_them() -> None:
    rows = parse_kitti_label_text(
        "\n".join([CAR, CAR.replace("car", "PEDESTRIAN"), CAR.replace("car", "vAn"), DONTCARE])
    )
    assert rows.names == ["Car", "Pedestrian", "Van"]
    np.testing.assert_array_equal(rows.dontcare, [[1.0, 2.0, 30.0, 40.0]])


def test_an_unknown_type_keeps_its_spelling() -> None:
    assert parse_kitti_label_text(CAR.replace("car", "bicycle")).names == ["bicycle"]


def test_class_labels_ignore_case() -> None:
    labels = class_labels(["car", "PEDESTRIAN", "Cyclist", "Van"], DEFAULT_CLASSES)
    np.testing.assert_array_equal(labels, [0, 1, 2, IGNORE_LABEL])
    np.testing.assert_array_equal(class_labels(["Car"], ("car",)), [0])


def _lower_case_labels(root) -> int:
    """Write every type of the KITTI copy's labels in lower case; the number of Car lines."""
    cars = 0
    for path in (root / "training" / "label_2").glob("*.txt"):
        lines = path.read_text().splitlines()
        cars += sum(line.split()[0] == "Car" for line in lines)
        path.write_text("".join(f"{line.split(' ', 1)[0].lower()} {line.split(' ', 1)[1]}\n"
                                for line in lines))  # fmt: skip
    return cars


def test_kitti_lower_case_labels_train_and_count_as_car(kitti_copy) -> None:
    before = KittiDataset(kitti_copy, "all").load_annotations("000000")
    cars = _lower_case_labels(kitti_copy)
    assert cars > 0
    after = KittiDataset(kitti_copy, "all").load_annotations("000000")
    assert after.names == before.names
    np.testing.assert_array_equal(after.labels, before.labels)
    np.testing.assert_array_equal(after.dontcare_boxes2d, before.dontcare_boxes2d)
    result = CliRunner().invoke(data, ["stats", str(kitti_copy)])
    assert result.exit_code == 0, result.output
    rows: dict[str, str] = {}  # the first table's row of each class: class, objects, ...
    for line in result.output.splitlines():
        if "│" in line:
            rows.setdefault(line.split("│")[1].strip(), line)
    assert "car" not in rows and "dontcare" not in rows, result.output
    assert rows["Car"].split("│")[2].strip() == str(cars), result.output


def test_dair_class_names_match_ignoring_case(dair_copy) -> None:
    path = dair_copy / "label" / "virtuallidar" / "000000.json"
    objects = json.loads(path.read_text())
    objects[0]["type"] = "car"
    objects[1]["type"] = "TRUCK"  # DAIR's own type, merged into Car
    path.write_text(json.dumps(objects))
    ann = DairV2XIDataset(dair_copy, "train", lidar_only=True).load_annotations("000000")
    assert ann.names[:2] == ["Car", "Car"]
    assert list(ann.labels[:2]) == [0, 0]
    own = DairV2XIDataset(dair_copy, "train", lidar_only=True, class_names=("car", "truck"))
    merged = own.load_annotations("000000")
    assert list(merged.labels[:2]) == [0, 0]
    kept = DairV2XIDataset(
        dair_copy, "train", lidar_only=True, class_merge=False, class_names=("car", "truck")
    ).load_annotations("000000")
    assert kept.names[:2] == ["Car", "Truck"]
    assert list(kept.labels[:2]) == [0, 1]
