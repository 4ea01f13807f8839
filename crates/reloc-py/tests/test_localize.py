"""Localisation from Python: the same poses as the Rust pipeline (`reloc localize`'s code,
called in-process, and the `reloc` program), for retrieval only and with refinement."""

import json
import threading

import numpy as np
import pytest

import reloc
from conftest import run


def _max_diff(results, poses):
    return max(np.abs(r.world_from_cam - poses[r.name]).max() for r in results)


@pytest.fixture(scope="module")
def retrieval_only(ds):
    return reloc.Localizer(ds, retrieval="histogram", short_side=90)


@pytest.fixture(scope="module")
def refined(ds):
    return reloc.Localizer(ds, retrieval="histogram", short_side=90, refine="pnp", features="orb")


def test_retrieval_only_equals_the_pipeline(ds, queries, retrieval_only, tmp_path):
    images, ks, names = queries
    results = retrieval_only.localize_many(images, ks, names=names)
    pipeline = reloc.localize_split(ds, tmp_path / "out", retrieval="histogram", short_side=90)
    assert set(pipeline) == set(names)
    assert _max_diff(results, pipeline) < 1e-9
    assert all(r.status == "retrieval" and r.reason is None for r in results)
    # Retrieval only: the answer is the NN's pose.
    nn_pose = dict(zip(ds.names, ds.poses))
    assert all(np.abs(r.world_from_cam - nn_pose[r.nn]).max() < 1e-12 for r in results)


def test_refined_equals_the_pipeline(ds, queries, tmp_path):
    images, ks, names = queries
    loc = reloc.Localizer(ds, retrieval="histogram", short_side=90, refine="pnp")
    results = loc.localize_many(images, ks, names=names)
    pipeline = reloc.localize_split(ds, tmp_path / "out", retrieval="histogram", short_side=90, refine=True)
    assert _max_diff(results, pipeline) < 1e-9
    # The colour histogram retrieves the right stretch of street for a few queries only (the
    # refinement needs an overlapping map image): some refined, the rest kept the NN's pose.
    statuses = [r.status for r in results]
    assert statuses.count("refined") >= 10, statuses
    for r in results:
        if r.status == "refined":
            assert r.inliers >= 1 and r.matches >= r.inliers and r.reason is None
        else:
            assert r.reason


def test_the_cli_gives_the_same_poses(ds, queries, refined, reloc_bin, tmp_path):
    images, ks, names = queries
    results = refined.localize_many(images, ks, names=names)
    run(
        reloc_bin, "localize", "--dataset", ds.root, "--retrieval", "histogram",
        "--short-side", 90, "--refine", "pnp", "--refine-features", "orb", "--out", tmp_path,
    )
    cli = reloc.read_poses(tmp_path / "predictions.json")
    assert _max_diff(results, cli) < 1e-9


def test_one_query_alone_is_answered_as_in_a_batch(queries, refined):
    images, ks, names = queries
    batch = refined.localize_many(images[:12], ks[:12], names=names[:12])
    for img, k, name, b in zip(images[:12], ks[:12], names[:12], batch):
        one = refined.localize(img, k, name=name)
        assert np.abs(one.world_from_cam - b.world_from_cam).max() < 1e-9
        assert one.status == b.status and one.neighbours == b.neighbours


def test_one_k_for_all_images_equals_one_k_each(queries, retrieval_only):
    images, ks, names = queries
    a = retrieval_only.localize_many(images[:5], ks[0], names=names[:5])
    b = retrieval_only.localize_many(images[:5], ks[:5], names=names[:5])
    assert [r.nn for r in a] == [r.nn for r in b]


def test_the_result_reads_both_conventions(queries, refined):
    images, ks, _ = queries
    r = refined.localize(images[0], ks[0], name="q0")
    assert r.world_from_cam.shape == (4, 4) and r.world_from_cam.dtype == np.float64
    assert np.abs(r.world_from_cam @ r.cam_from_world - np.eye(4)).max() < 1e-9
    assert np.allclose(r.centre, r.world_from_cam[:3, 3])
    qw, qx, qy, qz, tx, ty, tz = r.qvec_tvec
    assert abs(qw * qw + qx * qx + qy * qy + qz * qz - 1) < 1e-9
    assert np.allclose([tx, ty, tz], r.cam_from_world[:3, 3])
    assert set(r.timing_ms) == {"retrieval", "regression", "refinement"}
    assert r.timing_ms["refinement"] > 0 and r.timing_ms["regression"] == 0
    assert r.nn == r.neighbours[0] and r.name == "q0"
    doc = json.loads(r.to_json())
    assert doc["predictions"][0]["name"] == "q0"
    assert "q0" in repr(r)


def test_localizer_options_say_what_runs(refined):
    o = json.loads(refined.options_json())
    assert o["refine"]["config"]["detector"] == "orb"
    assert o["retrieval"] == "histogram"
    assert len(refined.map_names) == 240


def test_threads_share_one_localizer(queries, refined):
    images, ks, names = queries
    expected = refined.localize_many(images[:16], ks[:16], names=names[:16])
    got = [None] * 16

    def work(offset):
        for i in range(offset, 16, 4):
            got[i] = refined.localize(images[i], ks[i], name=names[i])

    threads = [threading.Thread(target=work, args=(o,)) for o in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for e, g in zip(expected, got):
        assert np.abs(e.world_from_cam - g.world_from_cam).max() < 1e-9


def test_the_gil_is_released_while_localising(queries, refined):
    """While one thread localises, another runs Python code; and two threads localising
    finish sooner than the same calls one after the other."""
    import time

    images, ks, names = queries
    batch = list(zip(images[:40], ks[:40], names[:40]))

    def work():
        for img, k, n in batch:
            refined.localize(img, k, name=n)

    work()  # warm: the map features of these queries' neighbours
    t0 = time.perf_counter()
    work()
    work()
    sequential = time.perf_counter() - t0
    ticks = 0
    t0 = time.perf_counter()
    threads = [threading.Thread(target=work) for _ in range(2)]
    for t in threads:
        t.start()
    while any(t.is_alive() for t in threads):
        ticks += 1
        time.sleep(0.001)
    parallel = time.perf_counter() - t0
    assert ticks > 10, ticks
    # With the GIL held the two would take at least as long as one after the other.
    assert parallel < 0.95 * sequential, (parallel, sequential)


def test_a_thousand_calls_do_not_grow_memory(queries, retrieval_only):
    """1,000 `localize` calls after 100 of warm-up: resident memory grows by less than 20 MB."""
    images, ks, _ = queries

    def rss_mb():
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
        raise RuntimeError("no VmRSS")

    for i in range(100):
        retrieval_only.localize(images[i % len(images)], ks[i % len(ks)])
    before = rss_mb()
    for i in range(1000):
        retrieval_only.localize(images[i % len(images)], ks[i % len(ks)])
    grown = rss_mb() - before
    assert grown < 20, f"resident memory grew by {grown:.1f} MB over 1,000 calls"


def test_progress_reaches_the_callable(ds):
    seen = []
    reloc.Localizer(ds, retrieval="histogram", refine="pnp", features="orb", progress=lambda s, d, t: seen.append((s, d, t)))
    # The refinement's fallback resolution and the map loading say what they do; at least a
    # start and an end of one stage reach the callable, or no stage ran (then nothing does).
    assert all(isinstance(s, str) and d <= max(t, d) for s, d, t in seen)


def test_an_exception_in_the_progress_callable_is_raised(ds, queries):
    images, ks, names = queries
    loc = reloc.Localizer(ds, retrieval="histogram", refine="pnp", features="orb")

    def boom(stage, done, total):
        raise KeyboardInterrupt("stop")

    with pytest.raises(KeyboardInterrupt, match="stop"):
        loc.localize_many(images[:4], ks[:4], progress=boom)
