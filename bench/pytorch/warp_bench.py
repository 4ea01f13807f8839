"""PyTorch forward-warping reference of `reloc synth-check` (paper Eq. 1), plain torch.

For 7-Scenes frames (frame-NNNNNN.{color.jpg,depth.png,pose.txt}; pose.txt = 4x4
camera-to-world; depth uint16 mm, 0 and 65535 invalid; intrinsics fx=fy=585, cx=320, cy=240 at
640x480), frame i is warped with its own depth into the pose of frame i+k at full resolution:

* back-project every valid source pixel: p_s = D(u,v) * ((u-cx)/fx, (v-cy)/fy, 1);
* p_t = R p_s + t with [R|t] = inv(pose_{i+k}) @ pose_i; drop points with z <= 1e-6;
* project and round to the nearest target pixel (pixel centres at integers, as the Rust
  `warp_into`: round(fx x/z + cx)); drop out-of-image points;
* z-buffer: per target pixel keep the smallest z (`scatter_reduce_(..., 'amin')`); among
  points tied at that z the lowest source index wins (the Rust scan order with strict `<`);
* the target pixel takes the winning source pixel's colour; holes are white.

Metrics per pair (as `reloc synth-check`): masked PSNR (8-bit scale, MSE over the 3 channels
of the filled pixels) of the warp vs the real frame i+k and of copying frame i, the filled
fraction; per k the means over pairs and the fraction of pairs where the warp wins.

Timing covers only the warp (geometry + z-buffer + colour gather into the output image), not
JPEG/PNG decoding (all frames are loaded before timing) nor the PSNR. One untimed warm-up warp.
Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np
import torch
from PIL import Image

DEFAULT_SEQ = "/work/shared/data/7scenes/redkitchen/seq-01"


def load_pose(path: str) -> np.ndarray:
    m = np.loadtxt(path, dtype=np.float64).reshape(4, 4)
    # Real 7-Scenes rotations are slightly non-orthonormal: project onto SO(3) like the Rust
    # reader (`Pose::from_world_from_cam_matrix`).
    u, _, vt = np.linalg.svd(m[:3, :3])
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    m = m.copy()
    m[:3, :3] = r
    m[3] = [0, 0, 0, 1]
    return m


def load_rgb(path: str) -> torch.Tensor:
    return torch.from_numpy(np.asarray(Image.open(path).convert("RGB")).copy())  # [H, W, 3] u8


def load_depth_m(path: str) -> torch.Tensor:
    raw = np.asarray(Image.open(path)).astype(np.int64)  # uint16 millimetres
    d = raw.astype(np.float32) * 1e-3
    d[(raw < 1) | (raw >= 65535)] = 0.0  # invalid
    return torch.from_numpy(d)  # [H, W] metres, 0 = invalid


class Warper:
    """Forward warp with a z-buffer for fixed intrinsics (same camera for source and target)."""

    def __init__(self, h: int, w: int, fx: float, fy: float, cx: float, cy: float, dtype):
        self.h, self.w = h, w
        self.fx, self.fy, self.cx, self.cy = fx, fy, cx, cy
        self.dtype = dtype
        v, u = torch.meshgrid(
            torch.arange(h, dtype=dtype), torch.arange(w, dtype=dtype), indexing="ij"
        )
        # Unit-depth rays of every source pixel, [H*W, 3].
        self.rays = torch.stack(
            [(u - cx) / fx, (v - cy) / fy, torch.ones_like(u)], -1
        ).reshape(-1, 3)
        self.n = h * w

    def warp(self, rgb: torch.Tensor, depth: torch.Tensor, t_ts: torch.Tensor):
        """`rgb [H,W,3] u8`, `depth [H,W]` metres (0 invalid), `t_ts [4,4]` target-from-source
        -> `(out [H,W,3] u8, filled [H*W] bool)`."""
        d = depth.reshape(-1).to(self.dtype)
        src = torch.nonzero(d > 0).squeeze(1)  # valid source pixels (ascending = scan order)
        ps = self.rays[src] * d[src].unsqueeze(1)  # [M, 3] source camera
        r = t_ts[:3, :3].to(self.dtype)
        t = t_ts[:3, 3].to(self.dtype)
        pt = torch.addmm(t, ps, r.T)  # [M, 3] target camera
        z = pt[:, 2]
        # round half away from zero == floor(x + 0.5) except at exact negative halves, which
        # lie outside the image anyway. Points behind the camera are masked out below (one
        # combined filter; their projections are garbage, inf or nan, and discarded).
        px = torch.floor(self.fx * pt[:, 0] / z + self.cx + 0.5)
        py = torch.floor(self.fy * pt[:, 1] / z + self.cy + 0.5)
        keep = (z > 1e-6) & (px >= 0) & (px < self.w) & (py >= 0) & (py < self.h)
        px, py, z, src = px[keep], py[keep], z[keep], src[keep]
        lin = py.long() * self.w + px.long()  # [M'] target pixel
        zf = z.float()
        zbuf = torch.full((self.n,), math.inf, dtype=torch.float32)
        zbuf.scatter_reduce_(0, lin, zf, reduce="amin", include_self=True)
        win = zf == zbuf[lin]  # nearest points (ties possible)
        owner = torch.full((self.n,), self.n, dtype=torch.long)
        owner.scatter_reduce_(0, lin[win], src[win], reduce="amin", include_self=True)
        filled = owner < self.n
        out = torch.full((self.n, 3), 255, dtype=torch.uint8)
        out[filled] = rgb.reshape(-1, 3)[owner[filled]]
        return out.reshape(self.h, self.w, 3), filled


def masked_psnr(a: torch.Tensor, b: torch.Tensor, mask: torch.Tensor) -> float:
    if not bool(mask.any()):
        return float("nan")
    da = a.reshape(-1, 3)[mask].double() - b.reshape(-1, 3)[mask].double()
    mse = float((da * da).mean())
    return math.inf if mse == 0.0 else 10.0 * math.log10(255.0 * 255.0 / mse)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seq", default=DEFAULT_SEQ, help="7-Scenes sequence folder")
    ap.add_argument("--k", default="5,10,20,40", help="frame offsets (default 5,10,20,40)")
    ap.add_argument("--stride", type=int, default=10, help="source frame stride (default 10)")
    ap.add_argument("--frames", type=int, default=None, help="frames in the sequence (default: count pose files)")
    ap.add_argument("--max-pairs", type=int, default=None, help="at most this many pairs per k (smoke runs)")
    ap.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (default 2)")
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float32",
                    help="geometry precision (the Rust code uses f64; default float32)")
    ap.add_argument("--fx", type=float, default=585.0)
    ap.add_argument("--fy", type=float, default=585.0)
    ap.add_argument("--cx", type=float, default=320.0)
    ap.add_argument("--cy", type=float, default=240.0)
    ap.add_argument("--size", choices=["full", "320x180"], default="full",
                    help="full 640x480, or 320x180 views (the issue's 180x320): centre crop to "
                         "640x360 (rows 60..419), then halve (colour 2x2 box average, depth the "
                         "pixel at (2y+1, 2x+1), as the Rust `resized_nearest`)")
    ap.add_argument("--sources", type=int, default=1,
                    help="source views per target: frame i, then i-2, i-4, ... (clamped at 0), "
                         "each filling only the pixels still empty; all are projected (no early "
                         "stop), so the time is that of N sources")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    ks = [int(s) for s in args.k.split(",") if s.strip()]
    n_frames = args.frames
    if n_frames is None:
        n_frames = sum(1 for f in os.listdir(args.seq) if f.endswith(".pose.txt"))
    pairs = []  # (k, i, j)
    for k in ks:
        kp = [(k, i, i + k) for i in range(0, max(n_frames - k, 0), max(args.stride, 1))]
        if args.max_pairs is not None:
            kp = kp[: args.max_pairs]
        pairs.extend(kp)
    if not pairs:
        raise SystemExit("no pairs")

    def p(i: int, ext: str) -> str:
        return os.path.join(args.seq, f"frame-{i:06d}.{ext}")

    def src_list(i: int) -> list:
        return [max(i - 2 * m, 0) for m in range(max(args.sources, 1))]

    fx, fy, cx, cy = args.fx, args.fy, args.cx, args.cy
    if args.size == "320x180":
        fx, fy, cx, cy = fx / 2, fy / 2, (cx + 0.5) / 2 - 0.5, (cy - 60 + 0.5) / 2 - 0.5

    def small_rgb(t: torch.Tensor) -> torch.Tensor:
        if args.size == "full":
            return t
        c = t[60:420].double()
        return ((c[0::2, 0::2] + c[1::2, 0::2] + c[0::2, 1::2] + c[1::2, 1::2]) / 4).round().to(torch.uint8)

    def small_depth(t: torch.Tensor) -> torch.Tensor:
        return t if args.size == "full" else t[60:420][1::2, 1::2].contiguous()

    t0 = time.perf_counter()
    sources = sorted({s for _, i, _ in pairs for s in src_list(i)})
    needed = sorted(set(sources) | {i for _, i, _ in pairs} | {j for _, _, j in pairs})
    rgb = {i: small_rgb(load_rgb(p(i, "color.jpg"))) for i in needed}
    pose = {i: load_pose(p(i, "pose.txt")) for i in needed}
    depth = {i: small_depth(load_depth_m(p(i, "depth.png"))) for i in sources}
    # Target-from-source transforms, computed (in float64) outside the timed region.
    t_ts = {
        (s, j): torch.from_numpy(np.linalg.inv(pose[j]) @ pose[s])
        for _, i, j in pairs
        for s in src_list(i)
    }
    load_s = time.perf_counter() - t0

    h, w = rgb[needed[0]].shape[:2]
    dtype = torch.float32 if args.dtype == "float32" else torch.float64
    warper = Warper(h, w, fx, fy, cx, cy, dtype)

    def warp_many(i: int, j: int):
        out, filled = None, None
        for s in src_list(i):
            o, f = warper.warp(rgb[s], depth[s], t_ts[(s, j)])
            if out is None:
                out, filled = o.reshape(-1, 3).clone(), f.clone()
            else:
                new = f & ~filled
                out[new] = o.reshape(-1, 3)[new]
                filled |= f
        return out.reshape(h, w, 3), filled

    k0, i0, j0 = pairs[0]
    warper.warp(rgb[i0], depth[i0], t_ts[(i0, j0)])  # warm-up

    per_pair = []  # (k, warp_psnr, copy_psnr, filled_fraction)
    warp_s = 0.0
    for k, i, j in pairs:
        start = time.perf_counter()
        out, filled = warp_many(i, j)
        warp_s += time.perf_counter() - start
        per_pair.append(
            (
                k,
                masked_psnr(out, rgb[j], filled),
                masked_psnr(rgb[i], rgb[j], filled),
                float(filled.float().mean()),
            )
        )

    results = []
    for k in ks:
        rows = [r for r in per_pair if r[0] == k and math.isfinite(r[1]) and math.isfinite(r[2])]
        n = max(len(rows), 1)
        results.append(
            {
                "k": k,
                "pairs": len(rows),
                "warp_psnr_db": round(sum(r[1] for r in rows) / n, 3),
                "copy_psnr_db": round(sum(r[2] for r in rows) / n, 3),
                "filled_fraction": round(sum(r[3] for r in rows) / n, 4),
                "warp_wins_fraction": round(sum(1 for r in rows if r[1] > r[2]) / n, 4),
            }
        )
    print(
        json.dumps(
            {
                "torch": torch.__version__,
                "impl": "plain torch (scatter_reduce_ amin z-buffer)",
                "threads": torch.get_num_threads(),
                "dtype": args.dtype,
                "seq": args.seq,
                "resolution": [w, h],
                "sources": max(args.sources, 1),
                "views_per_s": round(len(pairs) / warp_s, 2),
                "stride": args.stride,
                "warps": len(pairs),
                "load_s": round(load_s, 2),
                "warp_total_s": round(warp_s, 3),
                "ms_per_warp": round(warp_s * 1e3 / len(pairs), 2),
                "warps_per_s": round(len(pairs) / warp_s, 2),
                "results": results,
            }
        )
    )


if __name__ == "__main__":
    main()
