#!/usr/bin/env python3
"""Build the MobileNetV2 fixtures used by reloc-model's import tests.

Writes into crates/reloc-model/tests/fixtures/:
  tiny_mobilenet_v2.pth           torchvision.models.mobilenet_v2(width_mult=0.1) with random
                                  weights and randomised BatchNorm statistics, saved in PyTorch's
                                  *legacy* (non-zip) pickle format, the format of torchvision's
                                  own mobilenet_v2-b0353104.pth
  tiny_mobilenet_v2.safetensors   the same state dict as safetensors
  mobilenet_io.safetensors        input [2,3,64,96] (random, fixed seed) and the tiny network's
                                  eval-mode last feature map `tiny.features` [2,1280,2,3];
                                  `imagenet.pooled` [2,1280]: the global-average-pooled last
                                  feature map of torchvision's ImageNet file (RELOC_WEIGHTS,
                                  default ../shared/weights) on `pattern` [2,3,96,128], an input
                                  the Rust test recomputes from a formula:
                                  x[b,c,h,w] = sin(0.05*h*(c+1) + 0.07*w + b)

The network is torchvision's own class (same code path, same state-dict names, including
`classifier.*` and `num_batches_tracked`, which the Rust loader must drop). Reference outputs
are computed in eval mode in float64 from the float32 weights.

Usage: python3 tools/make_mobilenet_fixture.py   (needs torch, torchvision, safetensors)
"""
import math
import os

import torch
import torchvision
from safetensors.torch import save_file

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
OUT = os.path.join(ROOT, "crates", "reloc-model", "tests", "fixtures")
WEIGHTS = os.environ.get("RELOC_WEIGHTS", os.path.join(ROOT, "..", "shared", "weights"))


def pattern():
    b, c, h, w = torch.meshgrid(torch.arange(2), torch.arange(3), torch.arange(96),
                                torch.arange(128), indexing="ij")
    return torch.sin(0.05 * h * (c + 1) + 0.07 * w + b).float()


def main():
    torch.manual_seed(0)
    net = torchvision.models.mobilenet_v2(weights=None, width_mult=0.1, num_classes=10)
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.2, 0.2)
            m.running_var.uniform_(0.5, 1.5)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.2, 0.2)
            m.num_batches_tracked.fill_(7)
    net.eval()
    sd = net.state_dict()
    torch.save(sd, os.path.join(OUT, "tiny_mobilenet_v2.pth"), _use_new_zipfile_serialization=False)
    save_file({k: v.contiguous() for k, v in sd.items()},
              os.path.join(OUT, "tiny_mobilenet_v2.safetensors"))
    x = torch.randn(2, 3, 64, 96)
    with torch.no_grad():
        feats = net.double().features(x.double()).float()
    io = {"input": x, "tiny.features": feats.contiguous()}
    path = os.path.join(WEIGHTS, "mobilenet_v2-b0353104.pth")
    if os.path.isfile(path):
        big = torchvision.models.mobilenet_v2()
        big.load_state_dict(torch.load(path, map_location="cpu"))
        big.eval()
        with torch.no_grad():
            f = big.double().features(pattern().double())
            io["imagenet.pooled"] = f.mean(dim=(2, 3)).float().contiguous()
        print("imagenet.pooled", io["imagenet.pooled"].shape)
    save_file(io, os.path.join(OUT, "mobilenet_io.safetensors"))
    print("tiny features", feats.shape, "params", sum(p.numel() for p in net.parameters()))


if __name__ == "__main__":
    main()
