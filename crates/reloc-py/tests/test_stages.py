"""The stages from Python: the analysis returns its JSON as a dict and writes its figures;
the docs read like the README."""

import reloc


def test_analyze_returns_the_analysis_and_writes_figures(ds, tmp_path):
    a = reloc.analyze(ds, tmp_path)
    assert "train_yaw_modes_deg" in a
    assert (tmp_path / "analysis.json").is_file()
    assert (tmp_path / "yaw_hist.png").stat().st_size > 0


def test_help_reads_like_the_readme():
    assert "localize" in reloc.__doc__ and "world_from_cam" in reloc.__doc__
    for f in (reloc.open_dataset, reloc.evaluate, reloc.read_poses, reloc.write_poses, reloc.analyze, reloc.demo):
        assert f.__doc__ and len(f.__doc__) > 80, f
    assert reloc.Localizer.__doc__ and "localize" in reloc.Localizer.__doc__
    assert reloc.Localizer.localize.__doc__


def test_the_version_is_the_crates():
    assert reloc.__version__.count(".") == 2
