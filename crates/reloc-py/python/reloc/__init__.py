"""reloc: learned camera relocalisation from Python.

Given a map (posed images of a place) and a new photo, reloc says where the camera was: GeM
retrieval of the nearest map image, the relative pose regressor of OoD-Pose (Ng et al.,
"Reassessing the Limitations of CNN Methods for Camera Pose Regression") where a trained model
is given, then a geometric refinement (local features, the map's metric depth, PnP).

Five lines that localise a query::

    import reloc
    ds = reloc.open_dataset("7scenes/redkitchen")
    loc = reloc.Localizer(ds, retrieval="imagenet", refine="pnp")
    res = loc.localize(ds.image(ds.indices("test")[0]), ds.intrinsics[ds.indices("test")[0]])
    print(res.status, res.world_from_cam)

Conventions: images are ``(H, W, 3)`` ``uint8`` RGB numpy arrays, ``K`` the ``3x3``
intrinsics of the image as given, poses ``world_from_cam`` ``(4, 4)`` ``float64`` (camera x
right, y down, z forward; ``cam_from_world`` is what COLMAP writes). Long calls release the
GIL, so threads localise in parallel. Errors are :class:`reloc.errors.RelocError` and its
subclasses, a wrong argument a ``ValueError`` naming it. Progress: pass ``progress=`` a
callable ``f(stage, done, total)``, e.g. :func:`tqdm_progress`; messages go to the ``reloc``
logger.
"""

from __future__ import annotations

import json as _json
import os as _os
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

from . import errors
from ._reloc import Dataset, Localizer, Result, __version__
from ._reloc import analyze as _analyze
from ._reloc import demo as _demo
from ._reloc import evaluate_json as _evaluate_json
from ._reloc import fuse_depth as _fuse_depth
from ._reloc import synthesize as _synthesize
from ._reloc import train as _train
from ._reloc import generate_world as _generate_world
from ._reloc import localize_split as _localize_split
from ._reloc import open_dataset as _open_dataset
from ._reloc import read_poses as _read_poses
from ._reloc import write_poses as _write_poses
from .errors import DatasetError, InvalidOptionError, RelocError, WeightsError

PathLike = Union[str, "_os.PathLike[str]"]
Progress = Callable[[str, int, int], Any]

__all__ = [
    "Dataset",
    "DatasetError",
    "InvalidOptionError",
    "Localizer",
    "RelocError",
    "Result",
    "WeightsError",
    "analyze",
    "demo",
    "errors",
    "evaluate",
    "fuse_depth",
    "synthesize",
    "train",
    "generate_world",
    "localize_split",
    "open_dataset",
    "read_poses",
    "tqdm_progress",
    "write_poses",
]


def open_dataset(
    path: PathLike,
    seven_scenes: Optional[str] = None,
    poses: Optional[PathLike] = None,
    skip_bad: bool = False,
) -> Dataset:
    """Open a dataset folder in any layout reloc reads (reloc, Cambridge Landmarks, 7-Scenes,
    COLMAP, NVM, kapture; detected from its files).

    ``seven_scenes``: ``"file"`` (default: the dataset's intrinsics, else f = 585, raw depth) or
    ``"kinect"`` (colour f = 525, depth registered to colour). ``poses``: a pose file (hloc /
    COLMAP rows ``name qw qx qy qz tx ty tz``, ``cam_from_world``) replacing the dataset's
    poses, e.g. the SfM pseudo ground truth of 7-Scenes. ``skip_bad``: leave out unreadable
    entries (listed in ``Dataset.warnings``) instead of raising :class:`DatasetError`.

    The dataset has ``names``, ``poses`` (N x 4 x 4 ``world_from_cam``), ``intrinsics`` (N x 3 x
    3), ``sizes`` (N x 2, width and height), ``split`` (``"train"``: the map, ``"test"``: the
    queries), ``indices(split)``, and ``image(i)`` / ``depth(i)`` read on demand.
    """
    return _open_dataset(
        _os.fspath(path),
        seven_scenes or "file",
        None if poses is None else _os.fspath(poses),
        skip_bad,
    )


def read_poses(
    path: PathLike, format: Optional[str] = None, split: Optional[str] = None
) -> Dict[str, "Any"]:
    """Read poses as ``{name: world_from_cam (4, 4)}`` from a pose file (hloc results, Cambridge
    ``dataset_*.txt`` lists, reloc JSON predictions, a 7-Scenes ``.pose.txt``) or a dataset
    folder (``split``: ``"train"``, ``"test"`` or all). ``format`` overrides the detection:
    ``cambridge``, ``hloc``, ``7scenes``, ``reloc-json``, ``dataset``."""
    return _read_poses(_os.fspath(path), format, split)


def write_poses(path: PathLike, poses: Union[Mapping[str, Any], List[Result]], format: str = "reloc") -> None:
    """Write ``{name: world_from_cam}`` or a list of :class:`Result` as ``"reloc"`` JSON (what
    ``reloc eval`` reads, with the NN and refinement notes of Results), ``"hloc"`` (``name qw qx
    qy qz tx ty tz``, ``cam_from_world``) or ``"cambridge"``."""
    _write_poses(_os.fspath(path), poses if isinstance(poses, list) else dict(poses), format)


def evaluate(
    predictions: Union[PathLike, Mapping[str, Any], List[Result], Mapping[str, Any]],
    ground_truth: Union[PathLike, Dataset],
    split: Optional[str] = "test",
    thresholds: Optional[Sequence[Tuple[float, float]]] = None,
) -> Dict[str, Any]:
    """Score predictions against a ground truth exactly as ``reloc eval`` does.

    ``predictions``: a pose file, ``{name: world_from_cam}``, a list of :class:`Result`, or
    ``{method: any of those}`` for several methods. ``ground_truth``: a dataset folder (its
    ``split``), a pose file, ``{name: world_from_cam}``, or a :class:`Dataset` (its own poses
    and ``split``: a view or replaced poses count). ``thresholds``: ``(metres, degrees)``
    pairs for the recalls (default: reloc eval's).

    Returns ``{"scene", "methods": {method: {"median_translation_m", "median_rotation_deg",
    "recall": {"5cm,5deg": ...}, "count", "failed", ...}}, "report": <results.json>}``.
    """
    scene = None
    if isinstance(ground_truth, Dataset):
        # Its own poses and split (a view, or poses from a file, differ from its folder's).
        ds = ground_truth
        scene = ds.name
        idx = ds.indices(split) if split else range(len(ds))
        poses = ds.poses
        ground_truth = {ds.names[i]: poses[i] for i in idx}
    elif _is_path(ground_truth):
        ground_truth = _os.fspath(ground_truth)
    else:
        ground_truth = dict(ground_truth)
    if _is_path(predictions):
        methods = [(_stem(predictions), _os.fspath(predictions))]
    elif isinstance(predictions, list):
        methods = [("predictions", predictions)]
    elif isinstance(predictions, Mapping) and predictions and all(
        _is_path(v) or isinstance(v, (list, Mapping)) and not _looks_like_pose(v)
        for v in predictions.values()
    ):
        methods = [(str(k), _os.fspath(v) if _is_path(v) else v) for k, v in predictions.items()]
    elif isinstance(predictions, Mapping):
        methods = [("predictions", dict(predictions))]
    else:
        raise ValueError(
            "predictions: a path, a {name: world_from_cam} dict, a list of Results, or {method: one of those}"
        )
    report = _json.loads(
        _evaluate_json(
            methods,
            ground_truth,
            split,
            None if thresholds is None else [tuple(map(float, t)) for t in thresholds],
            scene,
        )
    )
    out: Dict[str, Any] = {"scene": report.get("scene"), "methods": {}, "report": report}
    for m in report.get("methods", []):
        s = m["summary"]
        out["methods"][m["method"]] = {
            "count": s["count"],
            "failed": s["failed"],
            "median_translation_m": s["median_translation_m"],
            "median_rotation_deg": s["median_rotation_deg"],
            "mean_translation_m": s.get("mean_translation_m"),
            "mean_rotation_deg": s.get("mean_rotation_deg"),
            # `within`: (metres, degrees, fraction of the queries within both).
            "recall": {f"{m_:g}m,{d:g}deg": f for m_, d, f in s.get("within", [])},
        }
    return out


def localize_split(
    dataset: Union[PathLike, Dataset],
    out: PathLike,
    retrieval: str = "histogram",
    short_side: int = 90,
    refine: bool = False,
    progress: Optional[Progress] = None,
) -> Dict[str, Any]:
    """Localise a dataset's test split against its training split as ``reloc localize`` does
    (its prediction files written into ``out``); returns ``{name: world_from_cam}``."""
    return _localize_split(
        dataset if isinstance(dataset, Dataset) else _os.fspath(dataset),
        _os.fspath(out),
        retrieval,
        short_side,
        refine,
        progress,
    )


def generate_world(
    out: PathLike,
    world: str = "street",
    seed: int = 0,
    size: Optional[Tuple[int, int]] = None,
    frames: Optional[Tuple[int, int]] = None,
    progress: Optional[Progress] = None,
) -> str:
    """Render a built-in world (``"street"``: a biased street walked in four directions, or
    ``"room"``) with exact depth into ``out`` as a reloc dataset; returns its folder.
    ``size``: ``(width, height)``; ``frames``: frames per training and per test sequence."""
    _generate_world(_os.fspath(out), world, seed, size, frames, progress)
    return _os.fspath(out)


def analyze(
    dataset: Union[PathLike, Dataset],
    out: PathLike,
    yaw_radius_deg: float = 5.0,
    radius_m: Optional[float] = None,
    progress: Optional[Progress] = None,
) -> Dict[str, Any]:
    """The pose-bias analysis of the paper's Sec. 3.1 (yaw histograms, trajectories, how far
    the test poses lie from the training poses), its figures written into ``out``; returns
    ``analysis.json`` as a dict."""
    ds = dataset if isinstance(dataset, Dataset) else _os.fspath(dataset)
    return _json.loads(_analyze(ds, _os.fspath(out), yaw_radius_deg, radius_m, progress))


def fuse_depth(
    dataset: Union[PathLike, Dataset],
    out: PathLike,
    sparse: str = "dataset",
    dense: str = "densify",
    short_side: Optional[int] = None,
    split: str = "train",
    seed: int = 0,
    progress: Optional[Progress] = None,
) -> Dict[str, Any]:
    """Fused depth (paper Sec. 3.2, ``reloc depth``): sparse metric depth (``"dataset"``: the
    frames' own RGB-D or rendered depth; ``"nvm:FILE"``, ``"colmap:DIR"``, ``"kapture:DIR"``:
    SfM points; ``"simulate"``) aligned with a dense relative prior (``"densify"``,
    ``"simulate"``, ``"files:DIR"``) by scale and shift, one map per frame of ``split`` written
    into ``out``. Returns the outcome (maps written, failures, errors against the dataset's own
    depth)."""
    ds = dataset if isinstance(dataset, Dataset) else _os.fspath(dataset)
    return _json.loads(_fuse_depth(ds, _os.fspath(out), sparse, dense, short_side, split, seed, progress))


def synthesize(
    dataset: Union[PathLike, Dataset],
    depth: PathLike,
    out: PathLike,
    mode: str = "out",
    per_image: int = 1,
    scene: Optional[str] = None,
    seed: int = 0,
    progress: Optional[Progress] = None,
) -> Dict[str, Any]:
    """Synthetic views (paper Sec. 3.2, ``reloc synth``): poses sampled around the training
    poses (``mode`` ``"in"``: small jitter; ``"out"``: large rotations and translations;
    ``"auto"``: spreads from the poses), rendered by forward-warping the nearest real images
    with the fused ``depth`` of :func:`fuse_depth`; written into ``out`` as a dataset with a
    contact sheet. Returns the outcome (views, usable views, mean filled fraction)."""
    ds = dataset if isinstance(dataset, Dataset) else _os.fspath(dataset)
    return _json.loads(
        _synthesize(ds, _os.fspath(depth), _os.fspath(out), mode, per_image, scene, seed, progress)
    )


def train(
    dataset: Union[PathLike, Dataset],
    depth: PathLike,
    out: PathLike,
    synth: str = "out",
    preset: str = "cpu",
    epochs: Optional[int] = None,
    steps: Optional[int] = None,
    backbone_weights: Optional[PathLike] = None,
    scene: Optional[str] = None,
    resume: bool = False,
    seed: int = 0,
    device: str = "cpu",
    progress: Optional[Progress] = None,
) -> Dict[str, Any]:
    """Train the relative pose regressor (paper Sec. 3.3, ``reloc train``) on real pairs and
    synthetic ones (``synth``: ``"none"``, ``"in"``, ``"out"``, ``"auto"``) made on the fly from
    the fused ``depth``; ``preset``: ``"cpu"`` (ImageNet MobileNetV2 frozen, correlation head;
    needs its weights), ``"cpu-tokens"``, ``"cpu-scratch"`` (weight-free), ``"paper"`` (the
    paper's ResNet-34 + Transformer, for a GPU) or a TOML file. ``out`` becomes a ``model``
    for :class:`Localizer`; ``resume=True`` continues a run. Returns the outcome (checkpoint,
    per-epoch metrics)."""
    ds = dataset if isinstance(dataset, Dataset) else _os.fspath(dataset)
    return _json.loads(
        _train(
            ds,
            _os.fspath(depth),
            _os.fspath(out),
            synth,
            preset,
            epochs,
            steps,
            None if backbone_weights is None else _os.fspath(backbone_weights),
            scene,
            resume,
            seed,
            device,
            progress,
        )
    )


def demo(
    out: PathLike,
    world: str = "street",
    quick: bool = True,
    seed: int = 0,
    imagenet_weights: Optional[PathLike] = None,
    progress: Optional[Progress] = None,
) -> str:
    """The whole method on a built-in world (``reloc demo``): world, analysis, fused depth,
    In- and Out-of-Distribution synthetic views, training, localisation, refinement, report.
    ``quick``: the smoke-test size (minutes); ``imagenet_weights``: torchvision's MobileNetV2
    (without it the weight-free preset runs). Returns the path of ``report.md``."""
    return _demo(
        _os.fspath(out),
        world,
        quick,
        seed,
        None if imagenet_weights is None else _os.fspath(imagenet_weights),
        progress,
    )


def tqdm_progress(**tqdm_kwargs: Any) -> Progress:
    """A ``progress`` callable that shows one tqdm bar per stage (needs ``tqdm``)."""
    from tqdm.auto import tqdm  # noqa: PLC0415 (optional dependency)

    state: Dict[str, Any] = {"stage": None, "bar": None}

    def update(stage: str, done: int, total: int) -> None:
        if stage != state["stage"]:
            if state["bar"] is not None:
                state["bar"].close()
            state["stage"] = stage
            state["bar"] = tqdm(total=total or None, desc=stage, **tqdm_kwargs)
        bar = state["bar"]
        if total and bar.total != total:
            bar.total = total
        bar.n = done
        bar.refresh()
        if total and done >= total:
            bar.close()
            state["stage"], state["bar"] = None, None

    return update


def _is_path(v: Any) -> bool:
    return isinstance(v, (str, _os.PathLike))


def _stem(p: PathLike) -> str:
    return _os.path.splitext(_os.path.basename(_os.fspath(p)))[0] or "predictions"


def _looks_like_pose(v: Any) -> bool:
    shape = getattr(v, "shape", None)
    if shape is not None:
        return tuple(shape) == (4, 4)
    return isinstance(v, list) and len(v) == 4 and all(isinstance(r, (list, tuple)) for r in v)
