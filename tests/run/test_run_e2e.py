"""``cod run`` end to end on a micro configuration: every stage, every report file and table."""

from __future__ import annotations

import json
import re

import cv2

from cod_core.benchmark.plan import CLASS_NAMES, NOISE_SETTINGS
from cod_core.benchmark.run_directory import STAGES

TABLE_KEYS = (
    "ap3d_loose",
    "ap3d_strict",
    "bbox",
    "branch_weights",
    "class_confusion",
    "cp",
    "cp_counts",
    "noise",
    "projection_ceiling",
)
COUNTS = re.compile(r"^\d+/\d+/\d+$")
WHOLE = re.compile(r"^\d+$")
NUMBER = re.compile(r"^(\d+\.\d|n/a)$")
SHARE_AND_IOU = re.compile(r"^(\d+\.\d \((0|1)\.\d\d\)|n/a)$")
COUNT_OR_DIFFERENCE = re.compile(r"^\d+(\.\d+)?(e[-+]\d+)?$")


def _check_table(table, key):
    width = len(table["columns"])
    assert table["rows"], f"table {key} has no rows"
    for row in table["rows"]:
        assert len(row) == width, f"table {key}: row {row} has {len(row)} cells, not {width}"
        labels = 2 if key in ("cp", "cp_counts", "noise", "branch_weights",
                              "class_confusion") else 1  # fmt: skip
        pattern = {"projection_ceiling": SHARE_AND_IOU, "cp_counts": COUNTS,
                   "branch_weights": COUNT_OR_DIFFERENCE,
                   "class_confusion": WHOLE}.get(key, NUMBER)  # fmt: skip
        for cell in row[labels:]:
            assert pattern.match(cell), f"table {key}: cell {cell!r} is not a percentage"
    return table


def test_micro_run_writes_every_artefact(micro_run, tmp_path):
    out = tmp_path / "run"
    result = micro_run("--detector", "pointpillars", "--out", str(out))
    assert result.exit_code == 0, result.output

    for stage in STAGES:
        assert (out / "stages" / f"{stage}.json").is_file(), stage
    report = json.loads((out / "report.json").read_text())
    assert report["benchmark"] is False and "NOT the benchmark" in report["note"]
    assert set(report["tables"]) == set(TABLE_KEYS)
    tables = {k: _check_table(report["tables"][k], k) for k in TABLE_KEYS}
    # the CP table holds matching and COD under each noise setting; the noise table adds projection
    assert len(tables["cp"]["rows"]) == 2 * len(NOISE_SETTINGS)
    assert len(tables["noise"]["rows"]) == 3 * len(NOISE_SETTINGS)
    assert len(tables["cp_counts"]["rows"]) == 4  # matching and COD, noise-free and paper noise
    for row in tables["cp_counts"]["rows"]:
        for cell in row[2:]:
            tcd, matched, gt = (int(v) for v in cell.split("/"))
            assert tcd <= matched <= gt
    # the class confusion: per method (detector alone, COD) and object class, the objects split
    # over own class, other classes and missed; its objects are the CP counts' objects
    confusion = tables["class_confusion"]
    assert [tuple(r[:2]) for r in confusion["rows"]] == [
        (m, c) for m in ("pointpillars alone", "COD") for c in ("Car", "Ped.", "Cyc.")
    ]
    cp_objects = {c: int(cell.split("/")[2]) for c, cell in zip(("Car", "Ped.", "Cyc."),
                                                                tables["cp_counts"]["rows"][0][2:])}  # fmt: skip
    for row in confusion["rows"]:
        assert int(row[-1]) == cp_objects[row[1]], row
    assert tables["bbox"]["columns"][1:4] == ["Car E", "Car M", "Car H"]
    # the projection ceiling: one row per noise setting (KITTI-format data has no "exact" row)
    assert len(tables["projection_ceiling"]["rows"]) == len(NOISE_SETTINGS)
    ceilings = json.loads((out / "eval" / "projection_ceiling.json").read_text())
    assert set(ceilings) == set(NOISE_SETTINGS)
    assert [r[0] for r in tables["ap3d_loose"]["rows"]] == [
        "pointpillars alone (projection)",
        "COD",
        "COD's 3D branch, raw detections",
    ]

    predictions = {f"{m}-{n}" for m in ("cod", "projection", "matching") for n in NOISE_SETTINGS}
    predictions.add("cod3d-none")  # COD's 3D branch alone, for the joint-training claim
    assert set(report["scores"]) == predictions
    for name in predictions:
        scores = report["scores"][name]
        assert set(scores["cp"]["cp"]) == set(CLASS_NAMES)
        assert scores["kitti_strict"]["settings"]["frames"] == 2
        assert (out / "predict" / name / "meta.json").is_file()
        assert len(list((out / "predict" / name / "data").glob("*.txt"))) == 2

    claims = report["claims"]
    assert [c["key"] for c in claims] == [
        "noisy_bbox_ratio",
        "noisy_cp",
        "clean_bbox_gap",
        "joint_3d_gap",
        "floor_bbox",
        "floor_3d",
    ]
    assert all(c["verdict"] in ("PASS", "FAIL", "UNTESTED") and c["numbers"] for c in claims)
    # a micro run may detect nothing: a claim on all-zero numbers says why it is untested
    assert all(bool(c.get("untested")) == (c["verdict"] == "UNTESTED") for c in claims)
    assert all(c["verdict"] != "UNTESTED" for c in claims if c["key"].startswith("floor"))
    assert set(report["timings_s"]) == {"data", "train", "predict", "evaluate"}
    assert set(report["training_timings_s"]) == {"cod", "image", "lidar"}
    assert report["versions"]["cod-core"]

    plots = report["artefacts"]["precision-recall plots"]
    assert sorted(p.split("/")[-1] for p in plots) == sorted(
        f"{m}_{c.lower()}.png" for m in ("bbox", "3d") for c in CLASS_NAMES
    )
    gallery = report["artefacts"]["gallery"]
    assert len(gallery) == 1
    for png in [*plots, *gallery]:
        picture = cv2.imread(png)
        assert picture is not None and picture.shape[0] > 100 and picture.shape[1] > 100, png

    markdown = (out / "report.md").read_text()
    for table in tables.values():
        assert table["title"] in markdown
    assert "NOT the benchmark" in markdown and "## Timings per stage" in markdown
    verdicts = ("**PASS**", "**FAIL**", "**UNTESTED**")
    assert sum(markdown.count(v) for v in verdicts) == len(claims)

    for table in tables.values():
        assert table["title"].split(" — ")[0] in result.output
    assert len(re.findall(r"\[(PASS|FAIL|UNTESTED)\]", result.output)) == len(claims)
    assert str(out / "report.md") in result.output
    assert "--seeds N judges them on the mean" in result.output  # one seed says what it is

    # a second call finds every stage done and prints the same tables
    again = micro_run("--detector", "pointpillars", "--out", str(out))
    assert again.exit_code == 0, again.output
    assert json.loads((out / "report.json").read_text()) == report
    for stage in STAGES:
        assert f"{stage}: done before" in again.output


def test_other_settings_in_the_same_out_are_refused(micro_run, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "run.json").write_text(json.dumps({"settings": {"detector": "second"}, "budget": {}}))
    result = micro_run("--detector", "pointpillars", "--out", str(out))
    assert result.exit_code == 1
    assert "holds a run with other settings" in result.output and "detector" in result.output


def test_unknown_detector_is_one_line(micro_run, tmp_path):
    result = micro_run("--detector", "no-such-detector", "--out", str(tmp_path / "r"))
    assert result.exit_code == 1
    assert result.output.strip().count("\n") == 0
    assert "registered detectors" in result.output


def test_user_data_without_held_out_frames_is_refused(micro_run, kitti_samples, tmp_path):
    """Six real KITTI frames without ImageSets: every frame is in train and in val, so the run
    would score its own training frames. It stops before training, in one line naming the root
    and the way out."""
    result = micro_run(
        "--detector",
        "pointpillars",
        "--data-root",
        str(kitti_samples),
        "--out",
        str(tmp_path / "r"),
    )
    assert result.exit_code == 1
    message = result.output.strip().splitlines()[-1]
    assert str(kitti_samples.resolve()) in message and "share 6 of the 6 val frames" in message
    assert "standard 3712/3769 lists" in message and "cod data split" in message
    assert not (tmp_path / "r" / "train").exists()
