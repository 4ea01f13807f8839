"""Fixtures of the Python package's tests: a small built-in world made once per session (the
quick demo's street: 128x72 images, 60 map and 90 query frames per sequence), and the `reloc`
binary of the same checkout for the comparisons with the CLI."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

import reloc

REQUIRED = os.environ.get("RELOC_REQUIRE_DATA") == "1"


@pytest.fixture(scope="session")
def world(tmp_path_factory):
    out = tmp_path_factory.mktemp("world") / "dataset"
    reloc.generate_world(out, world="street", seed=0, size=(128, 72), frames=(60, 90))
    return out


@pytest.fixture(scope="session")
def ds(world):
    return reloc.open_dataset(world)


@pytest.fixture(scope="session")
def queries(ds):
    idx = ds.indices("test")
    return (
        [ds.image(i) for i in idx],
        [ds.intrinsics[i] for i in idx],
        [ds.names[i] for i in idx],
    )


def _find_binary():
    if os.environ.get("RELOC_BIN"):
        return os.environ["RELOC_BIN"]
    root = Path(__file__).resolve().parents[3]
    target = Path(os.environ.get("CARGO_TARGET_DIR", root / "target"))
    for p in (target / "debug" / "reloc", target / "release" / "reloc"):
        if p.is_file():
            return str(p)
    return shutil.which("reloc")


@pytest.fixture(scope="session")
def reloc_bin():
    """The `reloc` program (RELOC_BIN, else the checkout's target/debug/reloc): skipped without
    one on a developer's machine, a failure under CI (RELOC_REQUIRE_DATA=1)."""
    b = _find_binary()
    if b is None:
        if REQUIRED:
            pytest.fail("no reloc binary: set RELOC_BIN (CI builds it with cargo test)")
        pytest.skip("no reloc binary (set RELOC_BIN)")
    return b


def run(binary, *args):
    r = subprocess.run([binary, *map(str, args)], capture_output=True, text=True, env={**os.environ, "RELOC_OFFLINE": "1"})
    assert r.returncode == 0, r.stderr
    return r
