"""CPU timings of the paper model in PyTorch, to compare with the Rust (burn) implementation
(crates/reloc-model/examples/bench_model.rs).

(a) train_step: one training step of ResNet-34 + RPR Transformer at BATCH pairs
    (2*BATCH images through the backbone in one batch), paper loss (beta=3, gamma=0),
    backward, Adam(lr=1e-4) step;
(b) resnet34_infer: ResNet-34 forward (eval mode, torch.no_grad) at 16 images
    (the Rust example's fixed batch; override with --infer-batch);
(c) head_fwd_bwd: the head alone (pre-processing MLP + Transformer + regressors), forward +
    loss + backward from random 512-d embeddings, BATCH pairs ([2*BATCH, 512] stacked);
    head_step: the same plus an Adam(lr=1e-4) step (the Rust example's `head_step_ms`).

Input 3x180x240 (override with --height/--width). One warm-up iteration each, then --iters
timed iterations; prints one JSON line (ms per iteration).
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import torch

from model import RelativePoseModel, pose_loss, resnet34_backbone, RprTransformer


def timed(fn, iters: int) -> float:
    fn()  # warm-up
    start = time.perf_counter()
    for _ in range(iters):
        fn()
    return (time.perf_counter() - start) * 1e3 / iters


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (default 2)")
    ap.add_argument("--iters", type=int, default=3, help="timed iterations after 1 warm-up (default 3)")
    ap.add_argument("--batch", type=int, default=16, help="pairs per train / head step (default 16)")
    ap.add_argument("--infer-batch", type=int, default=16, help="images for ResNet-34 inference (default 16)")
    ap.add_argument("--height", type=int, default=180)
    ap.add_argument("--width", type=int, default=240)
    ap.add_argument(
        "--only",
        default="train,infer,head",
        help="comma-separated subset of train,infer,head (default all)",
    )
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    b, h, w = args.batch, args.height, args.width
    only = set(s.strip() for s in args.only.split(",") if s.strip())
    res: dict = {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "interop_threads": torch.get_num_interop_threads(),
        "mkldnn": torch.backends.mkldnn.is_available(),
        "cpu": platform.processor() or platform.machine(),
        "iters": args.iters,
        "batch_pairs": b,
        "infer_batch": args.infer_batch,
        "input": [3, h, w],
    }

    if "train" in only:
        model = RelativePoseModel().train()
        res["params_total"] = sum(p.numel() for p in model.parameters())
        optim = torch.optim.Adam(model.parameters(), lr=1e-4)
        query = torch.randn(b, 3, h, w)
        nn_img = torch.randn(b, 3, h, w)
        t_star = torch.randn(b, 3)
        q_star = torch.nn.functional.normalize(torch.randn(b, 4), dim=1)

        def train_step():
            optim.zero_grad(set_to_none=True)
            t, q = model(query, nn_img)  # 2B images in one backbone pass
            loss = pose_loss(t, q, t_star, q_star, beta=3.0, gamma=0.0)
            loss.backward()
            optim.step()
            return loss.item()

        res["train_step_ms"] = round(timed(train_step, args.iters), 1)
        del model, optim

    if "infer" in only:
        backbone = resnet34_backbone().eval()
        images = torch.randn(args.infer_batch, 3, h, w)

        def infer():
            with torch.no_grad():
                return backbone(images).sum().item()

        ms = timed(infer, args.iters)
        res["resnet34_infer_ms"] = round(ms, 1)
        res["resnet34_infer_img_per_s"] = round(args.infer_batch * 1e3 / ms, 2)
        del backbone

    if "head" in only:
        head = RprTransformer().train()
        res["params_head"] = sum(p.numel() for p in head.parameters())
        emb = torch.randn(2 * b, 512)  # [queries; NNs]
        t_star = torch.randn(b, 3)
        q_star = torch.nn.functional.normalize(torch.randn(b, 4), dim=1)

        def head_step():
            head.zero_grad(set_to_none=True)
            t, q = head.forward_stacked(emb)
            loss = pose_loss(t, q, t_star, q_star, beta=3.0, gamma=0.0)
            loss.backward()
            return loss.item()

        res["head_fwd_bwd_ms"] = round(timed(head_step, args.iters), 2)

        # Same plus an Adam step: what the Rust example's `head_step_ms` times.
        head_optim = torch.optim.Adam(head.parameters(), lr=1e-4)

        def head_step_adam():
            loss = head_step()
            head_optim.step()
            return loss

        res["head_step_ms"] = round(timed(head_step_adam, args.iters), 2)

    print(json.dumps(res))


if __name__ == "__main__":
    main()
