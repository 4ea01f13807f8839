"""Localise real 7-Scenes redkitchen frames from Python: the map is frames 0-599, the queries
700-999, poses and scores from the SfM pseudo ground truth (`../shared/data`, see the README's
"Data and weights"); retrieval by GeM on the ImageNet MobileNetV2, then (`--refine`) PnP on
XFeat + LighterGlue matches with the RGB-D depth.

    pip install ./crates/reloc-py
    python examples/python/redkitchen.py [DATA] [--refine]
"""

import os
import sys
import time

import reloc


def main() -> None:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    data = args[0] if args else os.environ.get("RELOC_DATA", "../shared/data")
    pgt = os.path.join(data, "7scenes", "pgt", "redkitchen_seq-01_sfm.txt")
    # Colour f = 525 and the depth registered to colour (as `tools/refine_benchmark.sh` reads it).
    ds = reloc.open_dataset(os.path.join(data, "7scenes", "redkitchen"), seven_scenes="kinect", poses=pgt)
    ds = ds.with_split(train="0-599", test="700-999")
    print(ds)
    progress = reloc.tqdm_progress() if _has("tqdm") else None
    loc = reloc.Localizer(ds, retrieval="imagenet", refine="pnp" if "--refine" in sys.argv else None, progress=progress)
    q = ds.indices("test")
    t0 = time.perf_counter()
    results = loc.localize_many([ds.image(i) for i in q], ds.intrinsics[q], names=[ds.names[i] for i in q], progress=progress)
    secs = time.perf_counter() - t0
    m = reloc.evaluate(results, ds)["methods"]["predictions"]
    print(f"{len(results)} queries in {secs:.1f} s ({1e3 * secs / len(results):.0f} ms each)")
    print(f"median {100 * m['median_translation_m']:.2f} cm, {m['median_rotation_deg']:.2f} deg")
    for k, v in m["recall"].items():
        print(f"  within {k}: {v:.1%}")


def _has(module: str) -> bool:
    try:
        __import__(module)
        return True
    except ImportError:
        return False


if __name__ == "__main__":
    main()
