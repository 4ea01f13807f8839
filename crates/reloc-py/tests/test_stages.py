"""The stages from Python: the analysis returns its JSON as a dict and writes its figures;
the docs read like the README."""

import pytest

import reloc


def test_analyze_returns_the_analysis_and_writes_figures(ds, tmp_path):
    a = reloc.analyze(ds, tmp_path)
    assert "train_yaw_modes_deg" in a
    assert (tmp_path / "analysis.json").is_file()
    assert (tmp_path / "yaw_hist.png").stat().st_size > 0


def test_help_reads_like_the_readme():
    assert "localize" in reloc.__doc__ and "world_from_cam" in reloc.__doc__
    for f in (reloc.open_dataset, reloc.evaluate, reloc.read_poses, reloc.write_poses, reloc.analyze, reloc.demo, reloc.fuse_depth, reloc.synthesize, reloc.train):
        assert f.__doc__ and len(f.__doc__) > 80, f
    assert reloc.Localizer.__doc__ and "localize" in reloc.Localizer.__doc__
    assert reloc.Localizer.localize.__doc__


def test_the_version_is_the_crates():
    assert reloc.__version__.count(".") == 2


def test_depth_synthesis_training_and_a_model_from_python(ds, queries, tmp_path):
    """The paper's stages from Python, tiny: fused depth, Out-of-Distribution views, two
    training steps of the weight-free preset, then a Localizer with the model."""
    seen = []
    depth = reloc.fuse_depth(ds, tmp_path / "depth", sparse="dataset", dense="densify", short_side=48)
    assert depth["maps"] == len(ds.indices("train")) and not depth["failures"]
    views = reloc.synthesize(ds, tmp_path / "depth", tmp_path / "synth", mode="out", per_image=1)
    assert views["views"] == len(ds.indices("train")) and views["usable"] > 0
    assert (tmp_path / "synth" / "contact_sheet.png").is_file()
    outcome = reloc.train(
        ds, tmp_path / "depth", tmp_path / "model", synth="out", preset="cpu-scratch",
        epochs=1, steps=2, progress=lambda s, d, t: seen.append(s),
    )
    assert len(outcome["metrics"]) == 1 and (tmp_path / "model" / "config.json").is_file()
    assert any("training" in s for s in seen), seen
    images, ks, names = queries
    loc = reloc.Localizer(ds, model=tmp_path / "model")
    r = loc.localize(images[0], ks[0], name=names[0])
    assert r.status == "regressed" and r.timing_ms["regression"] > 0
    with pytest.raises(ValueError, match="synth"):
        reloc.train(ds, tmp_path / "depth", tmp_path / "m2", synth="sideways")
    with pytest.raises(ValueError, match="sparse"):
        reloc.fuse_depth(ds, tmp_path / "d2", sparse="lidar:x")
