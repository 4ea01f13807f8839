"""Evaluation and pose files from Python: `reloc.evaluate` equals `reloc eval` on the same files;
the readers and writers round-trip."""

import json

import numpy as np
import pytest

import reloc
from conftest import run


@pytest.fixture(scope="module")
def predictions(ds, queries, tmp_path_factory):
    images, ks, names = queries
    loc = reloc.Localizer(ds, retrieval="histogram")
    results = loc.localize_many(images, ks, names=names)
    path = tmp_path_factory.mktemp("pred") / "predictions.json"
    reloc.write_poses(path, results)
    return results, path


def test_evaluate_equals_reloc_eval(ds, predictions, reloc_bin, tmp_path):
    _, path = predictions
    mine = reloc.evaluate(path, ds.root)
    run(reloc_bin, "eval", "--pred", f"predictions={path}", "--gt", ds.root, "--out", tmp_path)
    theirs = json.loads((tmp_path / "results.json").read_text())
    a, b = mine["report"]["methods"][0], theirs["methods"][0]
    assert a["summary"] == b["summary"]
    assert mine["methods"]["predictions"]["median_translation_m"] == b["summary"]["median_translation_m"]


def test_results_dicts_and_files_evaluate_alike(ds, predictions):
    results, path = predictions
    from_file = reloc.evaluate(path, ds.root)["methods"]["predictions"]
    from_results = reloc.evaluate(results, ds)["methods"]["predictions"]
    from_dict = reloc.evaluate({r.name: r.world_from_cam for r in results}, ds.root)["methods"]["predictions"]
    # A 4x4 matrix becomes a quaternion, a Dataset as the ground truth goes through reloc's
    # JSON: the same errors to 1e-9 degree or metre, the same counts and recalls.
    for other in (from_results, from_dict):
        for key in ("median_translation_m", "median_rotation_deg", "mean_translation_m", "mean_rotation_deg"):
            assert abs(other[key] - from_file[key]) < 1e-9, key
        assert other["recall"] == from_file["recall"] and other["count"] == from_file["count"]
    assert from_file["count"] == len(results) and from_file["failed"] == 0
    assert all(0 <= f <= 1 for f in from_file["recall"].values())


def test_several_methods_at_once(ds, predictions):
    results, path = predictions
    both = reloc.evaluate({"file": path, "results": results}, ds.root)
    assert set(both["methods"]) == {"file", "results"}


def test_a_perfect_prediction_scores_zero(ds):
    idx = ds.indices("test")
    truth = {ds.names[i]: ds.poses[i] for i in idx}
    m = reloc.evaluate(truth, ds.root, thresholds=[(0.01, 1.0)])["methods"]["predictions"]
    assert m["median_translation_m"] < 1e-9 and m["median_rotation_deg"] < 1e-5
    assert m["recall"] == {"0.01m,1deg": 1.0}


# Cambridge lists hold 6 decimals of the centre and quaternion (as the dataset's own files).
@pytest.mark.parametrize("fmt, suffix, tol", [("hloc", ".txt", 1e-9), ("cambridge", ".txt", 1e-5), ("reloc", ".json", 1e-9)])
def test_pose_files_round_trip(ds, tmp_path, fmt, suffix, tol):
    poses = {ds.names[i]: ds.poses[i] for i in ds.indices("test")[:10]}
    path = tmp_path / f"poses_{fmt}{suffix}"
    reloc.write_poses(path, poses, format=fmt)
    back = reloc.read_poses(path)
    assert set(back) == set(poses)
    for k in poses:
        assert np.abs(back[k] - poses[k]).max() < tol


def test_a_dataset_folder_reads_as_poses(ds):
    test = reloc.read_poses(ds.root, split="test")
    assert len(test) == len(ds.indices("test"))


def test_bad_pose_files_name_the_file_and_line(tmp_path):
    p = tmp_path / "bad.txt"
    p.write_text("a.png 1 0 0 0 0 0 0\nb.png 1 0 nan 0 0 0 0\n")
    with pytest.raises(reloc.DatasetError, match="bad.txt:2"):
        reloc.read_poses(p)
    with pytest.raises(reloc.DatasetError, match="missing.txt"):
        reloc.read_poses(tmp_path / "missing.txt")
    with pytest.raises(ValueError, match="format"):
        reloc.read_poses(p, format="csv")


def test_bad_predictions_are_value_errors(ds):
    with pytest.raises(ValueError, match="predictions"):
        reloc.evaluate(42, ds.root)
    with pytest.raises(ValueError, match="4x4"):
        reloc.evaluate({"a.png": np.eye(3)}, ds.root)
