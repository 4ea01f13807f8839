"""Correctness check of warp_bench.Warper (a few seconds, 1 thread).

1. Identity transform: the warp reproduces the source on exactly its valid-depth pixels.
2. Frame SRC -> DST of redkitchen seq-01 against an independent NumPy float64 z-buffer
   (lexsort by target pixel, then depth, then source scan order): pixel counts where the
   filled mask and colours differ, for the torch float64 and float32 paths.
Exits non-zero if float64 differs or float32 differs on more than 0.1% of the pixels.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from warp_bench import DEFAULT_SEQ, Warper, load_depth_m, load_pose, load_rgb


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seq", default=DEFAULT_SEQ)
    ap.add_argument("--src", type=int, default=0)
    ap.add_argument("--dst", type=int, default=20)
    args = ap.parse_args()
    torch.set_num_threads(1)
    f = lambda i, e: f"{args.seq}/frame-{i:06d}.{e}"  # noqa: E731
    fx = fy = 585.0
    cx, cy = 320.0, 240.0
    rgb0 = load_rgb(f(args.src, "color.jpg"))
    d0 = load_depth_m(f(args.src, "depth.png"))
    h, w = d0.shape
    ok = True

    warper = Warper(h, w, fx, fy, cx, cy, torch.float64)
    out, filled = warper.warp(rgb0, d0, torch.eye(4, dtype=torch.float64))
    valid = d0.reshape(-1) > 0
    same_mask = bool((filled == valid).all())
    same_col = bool((out.reshape(-1, 3)[filled] == rgb0.reshape(-1, 3)[filled]).all())
    print(f"identity: filled == valid depth: {same_mask}, colours equal: {same_col}")
    ok &= same_mask and same_col

    t = np.linalg.inv(load_pose(f(args.dst, "pose.txt"))) @ load_pose(f(args.src, "pose.txt"))
    dm = d0.numpy().astype(np.float64)
    v, u = np.nonzero(dm > 0)
    d = dm[v, u]
    ps = np.stack([(u - cx) / fx * d, (v - cy) / fy * d, d], 1)
    pt = ps @ t[:3, :3].T + t[:3, 3]
    front = pt[:, 2] > 1e-6
    pt, u, v = pt[front], u[front], v[front]
    px = np.floor(fx * pt[:, 0] / pt[:, 2] + cx + 0.5).astype(np.int64)
    py = np.floor(fy * pt[:, 1] / pt[:, 2] + cy + 0.5).astype(np.int64)
    ins = (px >= 0) & (px < w) & (py >= 0) & (py < h)
    px, py, z, u, v = px[ins], py[ins], pt[ins, 2].astype(np.float32), u[ins], v[ins]
    lin = py * w + px
    src = v * w + u
    order = np.lexsort((src, z, lin))
    lin_s = lin[order]
    first = np.ones(len(order), bool)
    first[1:] = lin_s[1:] != lin_s[:-1]
    ref = np.full((h * w, 3), 255, np.uint8)
    ref[lin_s[first]] = rgb0.numpy().reshape(-1, 3)[src[order][first]]
    ref_mask = np.zeros(h * w, bool)
    ref_mask[lin_s[first]] = True
    for dtype, tol in ((torch.float64, 0), (torch.float32, h * w // 1000)):
        o, m = Warper(h, w, fx, fy, cx, cy, dtype).warp(rgb0, d0, torch.from_numpy(t))
        dm_ = int((m.numpy() != ref_mask).sum())
        dc = int((o.reshape(-1, 3).numpy() != ref).any(1).sum())
        print(f"{args.src} -> {args.dst}, {dtype}: mask differs on {dm_} px, colour on {dc} px (of {h * w})")
        ok &= dm_ <= tol and dc <= tol
    print("OK" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
