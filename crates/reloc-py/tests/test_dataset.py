"""Datasets from Python: arrays of the right shapes and types, images and depth on demand."""

from pathlib import Path

import numpy as np
import pytest

import reloc


def test_arrays_have_the_documented_shapes(ds):
    n = len(ds)
    # The street: four training walks of 60 frames, two test walks of 90.
    assert n == 420 and len(ds.indices("train")) == 240 and len(ds.indices("test")) == 180
    assert len(ds.names) == n and len(ds.split) == n
    assert ds.poses.shape == (n, 4, 4) and ds.poses.dtype == np.float64
    assert ds.intrinsics.shape == (n, 3, 3) and ds.intrinsics.dtype == np.float64
    assert ds.sizes.shape == (n, 2)
    assert set(ds.split) == {"train", "test"}
    assert len(ds.indices("train")) + len(ds.indices("test")) == n


def test_poses_are_rigid_and_intrinsics_pinhole(ds):
    r = ds.poses[:, :3, :3]
    eye = np.einsum("nij,nkj->nik", r, r)
    assert np.abs(eye - np.eye(3)).max() < 1e-9
    assert np.allclose(np.linalg.det(r), 1.0, atol=1e-9)
    assert np.all(ds.poses[:, 3] == [0, 0, 0, 1])
    k = ds.intrinsics
    assert np.all(k[:, 0, 0] > 0) and np.all(k[:, 1, 1] > 0)
    assert np.all(k[:, 2] == [0, 0, 1])
    # The principal point inside the image.
    assert np.all(k[:, 0, 2] < ds.sizes[:, 0]) and np.all(k[:, 1, 2] < ds.sizes[:, 1])


def test_image_and_depth_on_demand(ds):
    img = ds.image(0)
    w, h = ds.sizes[0]
    assert img.shape == (h, w, 3) and img.dtype == np.uint8
    assert img.std() > 0
    d = ds.depth(0)
    assert d.shape == (h, w) and d.dtype == np.float32
    assert np.isfinite(d).all() and (d > 0).mean() > 0.9


def test_frames_by_name_and_negative_index(ds):
    assert np.array_equal(ds.image(ds.names[3]), ds.image(3))
    assert np.array_equal(ds.image(-1), ds.image(len(ds) - 1))
    with pytest.raises(IndexError, match="index"):
        ds.image(len(ds))
    with pytest.raises(ValueError, match="no frame named"):
        ds.image("nope.png")
    with pytest.raises(ValueError, match="split"):
        ds.indices("validation")


def test_a_missing_dataset_is_a_dataset_error_naming_it(tmp_path):
    with pytest.raises(reloc.DatasetError, match="no-such-folder"):
        reloc.open_dataset(tmp_path / "no-such-folder")
    assert issubclass(reloc.DatasetError, reloc.RelocError)


def test_a_truncated_image_is_a_dataset_error_naming_the_file(ds, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(ds.root, copy)
    broken = reloc.open_dataset(copy)
    path = Path(broken.image_paths[0])
    assert path.is_relative_to(copy)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    with pytest.raises(reloc.DatasetError, match=path.name):
        broken.image(0)


def test_a_folder_that_is_no_dataset_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(reloc.RelocError):
        reloc.open_dataset(tmp_path)


def test_seven_scenes_reading_is_checked(world):
    with pytest.raises(ValueError, match="seven_scenes"):
        reloc.open_dataset(world, seven_scenes="kinnect")


def test_repr_says_what_it_holds(ds):
    assert "train" in repr(ds) and "test" in repr(ds)
