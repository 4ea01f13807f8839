"""The PyTorch side of bench/run_all.sh's comparisons: the same work as the Rust example
crates/reloc-model/examples/bench_compare.rs, one JSON line per comparison,
{"what": ..., "pytorch_ms": ...}, the median of --iters timed iterations after one warm-up.

  mobilenet_v2_infer_b16, resnet34_infer_b16: torchvision's network without its classifier,
      eval mode, torch.no_grad(), 16 random 3x180x240 images, the last feature map;
  train_step_finetuned_16_pairs: ResNet-34 + RPR Transformer (model.py), 16 pairs, both
      images through the backbone, L1 loss (beta = 3, gamma = 0), backward, Adam;
  train_step_frozen_16_pairs: the backbone's embeddings of the 32 images in eval mode under
      torch.no_grad(), then the head's forward, backward and Adam;
  head_step_16_pairs: the paper head alone from random 512-d embeddings of 16 pairs:
      forward, backward, Adam;
  localize_cpu_preset_16_queries: 16 query images 3x90x160 through MobileNetV2 (eval), the
      map pooled to the 3x5 token grid, a GeM (p = 3) descriptor, L2-normalised, against 1600
      map descriptors (matmul, argmax), the NN's cached pooled map gathered and the
      correlation head of reloc's `cpu` preset (class CorrelationHead below).
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from torch import nn
import torchvision

from model import RelativePoseModel, RprTransformer, pose_loss


def median_ms(fn, iters: int) -> float:
    fn()  # warm-up
    ms = []
    for _ in range(max(iters, 1)):
        start = time.perf_counter()
        fn()
        ms.append((time.perf_counter() - start) * 1e3)
    ms.sort()
    return ms[len(ms) // 2]


class CorrelationHead(nn.Module):
    """reloc's `cpu` preset head (`reloc_model::CorrelationHead`, `CorrelationConfig::cpu`):
    a 1x1 projection of each cell of both 3x5 maps to 128 channels, unit cells, the scaled
    (x5) cosine volume [B, 15 * 15], an MLP 225 -> 512 -> 512 (ReLU, dropout) -> t (3), q (4)."""

    def __init__(self, channels: int = 1280, proj: int = 128, cells: int = 15):
        super().__init__()
        self.proj = nn.Conv2d(channels, proj, 1)
        self.mlp = nn.Sequential(
            nn.Linear(cells * cells, 512), nn.ReLU(), nn.Dropout(0.1),
            nn.Linear(512, 512), nn.ReLU(), nn.Dropout(0.1),
        )
        self.translation = nn.Linear(512, 3)
        self.rotation = nn.Linear(512, 4)

    def unit_cells(self, maps: torch.Tensor) -> torch.Tensor:
        x = self.proj(maps).flatten(2)  # [B, D, T]
        return x / x.norm(dim=1, keepdim=True).clamp(min=1e-12)

    def forward(self, query: torch.Tensor, nn_pooled: torch.Tensor):
        corr = self.unit_cells(query).transpose(1, 2) @ self.unit_cells(nn_pooled) * 5.0
        x = self.mlp(corr.flatten(1))  # [B, 512]
        return self.translation(x), self.rotation(x) + torch.tensor([1.0, 0.0, 0.0, 0.0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--only", default="", help="comma-separated subset of the names above")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    only = set(s for s in args.only.split(",") if s)
    names = {"mobilenet_v2_infer_b16", "resnet34_infer_b16", "train_step_finetuned_16_pairs",
             "train_step_frozen_16_pairs", "head_step_16_pairs", "localize_cpu_preset_16_queries"}
    if only - names:
        ap.error(f"unknown comparison(s) {sorted(only - names)}; one of {sorted(names)}")
    wanted = lambda what: not only or what in only  # noqa: E731
    h, w, pairs = 180, 240, 16

    def report(what: str, ms: float, **extra) -> None:
        print(json.dumps({"what": what, "pytorch_ms": round(ms, 1), **extra}), flush=True)

    nets = {
        "mobilenet_v2_infer_b16": lambda: torchvision.models.mobilenet_v2().features,
        "resnet34_infer_b16": lambda: nn.Sequential(*list(torchvision.models.resnet34().children())[:-2]),
    }
    for what, make in nets.items():
        if not wanted(what):
            continue
        net = make().eval()
        images = torch.randn(16, 3, h, w)

        def infer():
            with torch.no_grad():
                net(images).sum().item()

        report(what, median_ms(infer, args.iters))

    t_star = torch.randn(pairs, 3)
    q_star = torch.nn.functional.normalize(torch.randn(pairs, 4), dim=1)
    if wanted("train_step_finetuned_16_pairs"):
        model = RelativePoseModel().train()
        optim = torch.optim.Adam(model.parameters(), lr=1e-4)
        query, nn_img = torch.randn(pairs, 3, h, w), torch.randn(pairs, 3, h, w)

        def step():
            optim.zero_grad(set_to_none=True)
            t, q = model(query, nn_img)
            pose_loss(t, q, t_star, q_star, beta=3.0, gamma=0.0).backward()
            optim.step()

        report("train_step_finetuned_16_pairs", median_ms(step, args.iters))
        del model, optim

    def head_update(head, optim, emb):
        """One Adam step of the head on stacked embeddings `emb` [2B, 512] (Eq. 3, beta 3)."""
        optim.zero_grad(set_to_none=True)
        t, q = head.forward_stacked(emb)
        pose_loss(t, q, t_star, q_star, beta=3.0, gamma=0.0).backward()
        optim.step()

    if wanted("train_step_frozen_16_pairs"):
        backbone = torchvision.models.resnet34()
        backbone.fc = nn.Identity()
        backbone.eval()
        head = RprTransformer().train()
        optim = torch.optim.Adam(head.parameters(), lr=1e-4)
        images = torch.randn(2 * pairs, 3, h, w)

        def frozen_step():
            with torch.no_grad():
                emb = backbone(images)  # [2B, 512]
            head_update(head, optim, emb)

        report("train_step_frozen_16_pairs", median_ms(frozen_step, args.iters))

    if wanted("head_step_16_pairs"):
        head = RprTransformer().train()
        optim = torch.optim.Adam(head.parameters(), lr=1e-4)
        emb = torch.randn(2 * pairs, 512)

        def head_step():
            head_update(head, optim, emb)

        report("head_step_16_pairs", median_ms(head_step, args.iters))

    if wanted("localize_cpu_preset_16_queries"):
        queries, map_len = 16, 1600
        net = torchvision.models.mobilenet_v2().features.eval()
        head = CorrelationHead().eval()
        map_desc = torch.nn.functional.normalize(torch.randn(map_len, 1280), dim=1)
        map_pooled = torch.rand(map_len, 1280, 3, 5)
        images = torch.randn(queries, 3, 90, 160)

        def localize():
            with torch.no_grad():
                features = net(images)  # [Q, 1280, 3, 5]
                pooled = torch.nn.functional.adaptive_avg_pool2d(features, (3, 5))
                gem = features.clamp(min=1e-6).pow(3).mean((2, 3)).pow(1 / 3)
                desc = torch.nn.functional.normalize(gem, dim=1)
                nn_idx = (desc @ map_desc.T).argmax(1)
                t, q = head(pooled, map_pooled.index_select(0, nn_idx))
                t.sum().item(), q.sum().item()

        ms = median_ms(localize, args.iters)
        report("localize_cpu_preset_16_queries", ms, images_per_s=round(queries * 1e3 / ms, 1))


if __name__ == "__main__":
    main()
