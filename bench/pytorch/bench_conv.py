"""PyTorch side of `crates/reloc-model/examples/bench_conv.rs`: ResNet-34's convolutions one
by one (batch 16, 3x180x240 input), forward time and GFLOP/s of each distinct shape, one JSON
line each, then the total weighted by how often the network uses each shape.

    python bench_conv.py [--threads 2] [--iters 5] [--batch 16] [--pass forward]

`--pass input_grad` / `weight_grad` time the input's or the weight's gradient given the
output's (`aten.convolution_backward` with one output), as the Rust side's PASS.
"""
import argparse
import json
import time

import torch
import torch.nn.functional as F

SHAPES = [  # name, c_in, c_out, (h, w), k, stride, uses
    ("conv1 7x7/2 3-64", 3, 64, (180, 240), 7, 2, 1),
    ("layer1 3x3 64-64", 64, 64, (45, 60), 3, 1, 6),
    ("layer2 3x3/2 64-128", 64, 128, (45, 60), 3, 2, 1),
    ("layer2 1x1/2 64-128", 64, 128, (45, 60), 1, 2, 1),
    ("layer2 3x3 128-128", 128, 128, (23, 30), 3, 1, 7),
    ("layer3 3x3/2 128-256", 128, 256, (23, 30), 3, 2, 1),
    ("layer3 1x1/2 128-256", 128, 256, (23, 30), 1, 2, 1),
    ("layer3 3x3 256-256", 256, 256, (12, 15), 3, 1, 11),
    ("layer4 3x3/2 256-512", 256, 512, (12, 15), 3, 2, 1),
    ("layer4 1x1/2 256-512", 256, 512, (12, 15), 1, 2, 1),
    ("layer4 3x3 512-512", 512, 512, (6, 8), 3, 1, 5),
]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--pass", dest="pass_", default="forward",
                    choices=["forward", "input_grad", "weight_grad"])
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    total_ms = total_gflop = 0.0
    with torch.no_grad():
        for name, c_in, c_out, (h, w), k, stride, uses in SHAPES:
            x = torch.randn(a.batch, c_in, h, w)
            wt = torch.randn(c_out, c_in, k, k) * 0.1
            y = F.conv2d(x, wt, None, stride, k // 2)
            oh, ow = y.shape[2:]
            dy = torch.randn_like(y)
            mask = [a.pass_ == "input_grad", a.pass_ == "weight_grad", False]
            if a.pass_ == "forward":
                run = lambda: F.conv2d(x, wt, None, stride, k // 2)
            else:
                run = lambda: torch.ops.aten.convolution_backward(
                    dy, x, wt, None, [stride] * 2, [k // 2] * 2, [1, 1], False, [0, 0], 1, mask)
            run()
            gflop = 2.0 * a.batch * c_out * oh * ow * c_in * k * k * 1e-9
            ms = []
            for _ in range(a.iters):
                t = time.perf_counter()
                run()
                ms.append((time.perf_counter() - t) * 1e3)
            med = sorted(ms)[len(ms) // 2]
            total_ms += med * uses
            total_gflop += gflop * uses
            print(json.dumps({"conv": name, "pass": a.pass_, "out": [oh, ow], "uses": uses, "ms": round(med, 2),
                              "gflop_per_s": round(gflop / med * 1e3, 1)}))
    print(json.dumps({"conv": "all of ResNet-34", "pass": a.pass_, "ms": round(total_ms, 1),
                      "gflop_per_s": round(total_gflop / total_ms * 1e3, 1)}))


if __name__ == "__main__":
    main()
