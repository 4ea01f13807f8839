"""Bad input from Python: each an exception naming the argument or the file, never a crash."""

import numpy as np
import pytest

import reloc


@pytest.fixture(scope="module")
def loc(ds):
    return reloc.Localizer(ds, retrieval="histogram")


def test_a_2d_array_is_a_value_error_naming_image(loc, queries):
    _, ks, _ = queries
    with pytest.raises(ValueError, match=r"image: shape \[72, 128\]"):
        loc.localize(np.zeros((72, 128), np.uint8), ks[0])


def test_a_float_image_is_a_value_error_saying_how_to_convert(loc, queries):
    _, ks, _ = queries
    with pytest.raises(ValueError, match="image: dtype float64, expected uint8"):
        loc.localize(np.zeros((72, 128, 3)), ks[0])


def test_a_non_contiguous_array_is_a_value_error(loc, queries):
    images, ks, _ = queries
    with pytest.raises(ValueError, match="not C-contiguous.*ascontiguousarray"):
        loc.localize(images[0][:, ::-1], ks[0])
    # The fix the message gives works.
    assert loc.localize(np.ascontiguousarray(images[0][:, ::-1]), ks[0]).nn


def test_not_an_array_is_a_value_error(loc, queries):
    _, ks, _ = queries
    with pytest.raises(ValueError, match="image: expected a numpy array.*list"):
        loc.localize([[1, 2, 3]], ks[0])


def test_a_tiny_image_is_refused(loc, queries):
    _, ks, _ = queries
    with pytest.raises(ValueError, match="too small"):
        loc.localize(np.zeros((4, 4, 3), np.uint8), ks[0])


def test_a_4x4_k_is_a_value_error_naming_k(loc, queries):
    images, _, _ = queries
    with pytest.raises(ValueError, match="K: a 4x4 matrix, expected 3x3"):
        loc.localize(images[0], np.eye(4))


@pytest.mark.parametrize(
    "k, message",
    [
        ([[100, 1, 64], [0, 100, 36], [0, 0, 1]], "no skew"),
        ([[np.nan, 0, 64], [0, 100, 36], [0, 0, 1]], "not finite"),
        ([[-100, 0, 64], [0, 100, 36], [0, 0, 1]], "K:"),
        ("fx", "K: expected a 3x3"),
    ],
)
def test_bad_intrinsics_are_value_errors(loc, queries, k, message):
    images, _, _ = queries
    with pytest.raises(ValueError, match=message):
        loc.localize(images[0], k)


def test_mismatched_lists_are_value_errors(loc, queries):
    images, ks, _ = queries
    with pytest.raises(ValueError, match="Ks: 2 intrinsic matrices for 3 images"):
        loc.localize_many(images[:3], ks[:2])
    with pytest.raises(ValueError, match="names: 1 names for 3 images"):
        loc.localize_many(images[:3], ks[0], names=["a"])
    with pytest.raises(ValueError, match=r"images\[1\]: dtype"):
        loc.localize_many([images[0], images[1].astype(np.float32)], ks[0])


def test_unknown_options_name_the_argument(ds):
    with pytest.raises(ValueError, match="retrieval"):
        reloc.Localizer(ds, retrieval="netvlad")
    with pytest.raises(ValueError, match="take"):
        reloc.Localizer(ds, retrieval="histogram", take="translation")
    with pytest.raises(ValueError, match="refine"):
        reloc.Localizer(ds, retrieval="histogram", refine="icp")
    with pytest.raises(ValueError, match="top_k"):
        reloc.Localizer(ds, retrieval="histogram", top_k=0)
    with pytest.raises(ValueError, match="device"):
        reloc.Localizer(ds, retrieval="histogram", device="tpu")
    with pytest.raises(ValueError, match="map"):
        reloc.Localizer(42)


def test_option_errors_are_reloc_errors_and_value_errors(ds):
    with pytest.raises(reloc.InvalidOptionError, match="unknown refinement features `surf`"):
        reloc.Localizer(ds, retrieval="histogram", refine="pnp", features="surf")
    with pytest.raises(reloc.InvalidOptionError, match="trained backbone"):
        reloc.Localizer(ds, retrieval="gem")
    assert issubclass(reloc.InvalidOptionError, ValueError)


def test_a_missing_model_names_its_folder(ds, tmp_path):
    with pytest.raises(reloc.RelocError, match="no-model"):
        reloc.Localizer(ds, model=tmp_path / "no-model")


def test_missing_weights_are_a_weights_error(ds, tmp_path):
    with pytest.raises(reloc.WeightsError):
        reloc.Localizer(ds, retrieval="imagenet", imagenet_weights=tmp_path / "none.pth")
