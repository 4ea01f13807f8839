#!/usr/bin/env python3
"""Build the fixture of reloc-train's "one training step equals PyTorch's" test.

A tiny relative pose model, the same architecture as reloc's (`step_model_config()` in
crates/reloc-train/tests/step_equals_pytorch.rs):
  backbone  torchvision-layout ResNet, BasicBlock, blocks [1,1,1,1], stem 4, planes 4/8/16/32
            (32-d global-average-pooled embedding), BatchNorm in training mode (batch statistics)
  head      pre-processing [Linear(32,64), ReLU, BatchNorm1d(64), Linear(64,32)] on the stacked
            [2B, 32] embeddings; learnt positional encoding Embedding(2, 8) concatenated -> 40-d
            tokens; one post-norm Transformer encoder layer (2 heads of 20, feed-forward 48, ReLU,
            LayerNorm eps 1e-5, dropout 0); the NN token -> translation [Linear(40,24), ReLU,
            Linear(24,3)] and quaternion [Linear(40,24), ReLU, Linear(24,4)] regressors
  loss      paper Eq. 3 as reloc's `pose_loss`: q normalised, min(|q - q*|_1, |q + q*|_1) e^beta +
            |t - t*|_1 e^gamma, beta = 3, gamma = 0, weighted mean (weights 1, 1, 0.5)
  optimiser torch.optim.Adam(lr=1e-3, betas=(0.9, 0.999), eps=1e-5): burn's AdamConfig defaults
            (burn's epsilon default is 1e-5; PyTorch's is 1e-8)

Weights are random (fixed seed) and written with burn's module paths and layouts
(`backbone.Resnet.layer1.0.conv1.weight`, BatchNorm `gamma`/`beta`, Linear weights [in, out]),
so the Rust test loads them with `load_safetensors`. Written into
crates/reloc-train/tests/fixtures/step.safetensors:
  before.<key>   every tensor of the model before the step
  after.<key>    every tensor after one Adam step (parameters and BatchNorm running statistics)
  after_biased_var.<bn>.running_var
                 the running variance updated with the *biased* batch variance (burn's
                 convention; PyTorch's is the unbiased one, n/(n-1) larger)
  query, nn      [3, 3, 32, 48] ImageNet-normalised inputs; t_star [3, 3], q_star [3, 4] (unit),
  weights [3, 1]; loss [1]: the step's loss

Computed in float64 from float32 weights (the reference), stored as float32.

Usage: python3 tools/make_step_fixture.py   (needs torch, safetensors; not needed by tests)
"""
import math
import os

import torch
import torch.nn.functional as F
from safetensors.torch import save_file

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "crates", "reloc-train",
                   "tests", "fixtures")
B, H, W = 3, 32, 48
EMB, PRE, POS, HEADS, FF, HID = 32, 64, 8, 2, 48, 24
D = EMB + POS
BETA, GAMMA, LR = 3.0, 0.0, 1e-3


def make_weights(g):
    w = {}

    def conv(name, cout, cin, k):
        std = math.sqrt(2.0 / (cout * k * k))
        w[name + ".weight"] = torch.randn(cout, cin, k, k, generator=g) * std

    def bn(name, c):
        w[name + ".gamma"] = 1.0 + 0.2 * torch.randn(c, generator=g)
        w[name + ".beta"] = 0.1 * torch.randn(c, generator=g)
        w[name + ".running_mean"] = 0.1 * torch.randn(c, generator=g)
        w[name + ".running_var"] = 0.5 + torch.rand(c, generator=g)

    def linear(name, cin, cout):
        bound = 1.0 / math.sqrt(cin)
        w[name + ".weight"] = (torch.rand(cin, cout, generator=g) * 2 - 1) * bound  # burn: [in, out]
        w[name + ".bias"] = (torch.rand(cout, generator=g) * 2 - 1) * bound

    p = "backbone.Resnet."
    conv(p + "conv1", 4, 3, 7)
    bn(p + "bn1", 4)
    cin = 4
    for i, planes in enumerate([4, 8, 16, 32]):
        l = f"{p}layer{i + 1}.0."
        stride = 1 if i == 0 else 2
        conv(l + "conv1", planes, cin, 3)
        bn(l + "bn1", planes)
        conv(l + "conv2", planes, planes, 3)
        bn(l + "bn2", planes)
        if stride != 1 or cin != planes:
            conv(l + "downsample.conv", planes, cin, 1)
            bn(l + "downsample.bn", planes)
        cin = planes
    h = "head.Transformer."
    linear(h + "pre.linear1", EMB, PRE)
    bn(h + "pre.bn", PRE)
    linear(h + "pre.linear2", PRE, EMB)
    w[h + "pos_encoding.weight"] = torch.randn(2, POS, generator=g)
    e = h + "encoder.layers.0."
    for n in ["query", "key", "value", "output"]:
        linear(e + "mha." + n, D, D)
    for n in ["norm_1", "norm_2"]:
        w[e + n + ".gamma"] = 1.0 + 0.1 * torch.randn(D, generator=g)
        w[e + n + ".beta"] = 0.1 * torch.randn(D, generator=g)
    linear(e + "pwff.linear_inner", D, FF)
    linear(e + "pwff.linear_outer", FF, D)
    for r, out in [("translation", 3), ("rotation", 4)]:
        linear(h + r + ".linear1", D, HID)
        linear(h + r + ".linear2", HID, out)
    w["gem.p"] = torch.tensor([3.0])
    return {k: v.float() for k, v in w.items()}


BIASED = {}


def batch_norm(x, w, name, stats):
    """Training-mode BatchNorm over dim 1 (batch statistics); PyTorch's running update (unbiased
    batch variance), and in BIASED the same update with the biased batch variance."""
    dims = [d for d in range(x.dim()) if d != 1]
    var_b = x.detach().var(dim=dims, unbiased=False)
    old = BIASED.get(name, stats[name + ".running_var"].clone())
    BIASED[name] = 0.9 * old + 0.1 * var_b
    y = F.batch_norm(x, stats[name + ".running_mean"], stats[name + ".running_var"],
                     w[name + ".gamma"], w[name + ".beta"], training=True, momentum=0.1, eps=1e-5)
    return y


def forward(w, stats, query, nn):
    p = "backbone.Resnet."
    x = torch.cat([query, nn], 0)
    x = F.conv2d(x, w[p + "conv1.weight"], stride=2, padding=3)
    x = F.relu(batch_norm(x, w, p + "bn1", stats))
    x = F.max_pool2d(x, 3, 2, 1)
    for i in range(4):
        l = f"{p}layer{i + 1}.0."
        stride = 1 if i == 0 else 2
        idt = x
        if l + "downsample.conv.weight" in w:
            idt = batch_norm(F.conv2d(x, w[l + "downsample.conv.weight"], stride=stride), w,
                             l + "downsample.bn", stats)
        o = F.relu(batch_norm(F.conv2d(x, w[l + "conv1.weight"], stride=stride, padding=1), w,
                              l + "bn1", stats))
        o = batch_norm(F.conv2d(o, w[l + "conv2.weight"], padding=1), w, l + "bn2", stats)
        x = F.relu(o + idt)
    emb = x.mean(dim=(2, 3))  # [2B, 32]
    h = "head.Transformer."
    lin = lambda x, n: x @ w[n + ".weight"] + w[n + ".bias"]
    y = F.relu(lin(emb, h + "pre.linear1"))
    y = batch_norm(y, w, h + "pre.bn", stats)
    y = lin(y, h + "pre.linear2")  # [2B, 32]
    y = y.reshape(2, B, EMB).transpose(0, 1)  # [B, 2, 32]
    pos = w[h + "pos_encoding.weight"].unsqueeze(0).expand(B, 2, POS)
    t = torch.cat([y, pos], 2)  # [B, 2, 40]
    e = h + "encoder.layers.0."
    dk = D // HEADS
    split = lambda z: z.reshape(B, 2, HEADS, dk).transpose(1, 2)  # [B, H, 2, dk]
    q, k, v = (split(lin(t, e + "mha." + n)) for n in ["query", "key", "value"])
    att = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(dk), dim=-1)
    ctx = (att @ v).transpose(1, 2).reshape(B, 2, D)
    t = F.layer_norm(t + lin(ctx, e + "mha.output"), (D,), w[e + "norm_1.gamma"],
                     w[e + "norm_1.beta"], 1e-5)
    ff = lin(F.relu(lin(t, e + "pwff.linear_inner")), e + "pwff.linear_outer")
    t = F.layer_norm(t + ff, (D,), w[e + "norm_2.gamma"], w[e + "norm_2.beta"], 1e-5)
    o = t[:, 1, :]  # NN position
    reg = lambda n: lin(F.relu(lin(o, h + n + ".linear1")), h + n + ".linear2")
    return reg("translation"), reg("rotation")


def pose_loss(t, q, t_star, q_star, weights):
    qn = q / q.pow(2).sum(1, keepdim=True).sqrt().clamp_min(1e-8)
    lq = torch.minimum((qn - q_star).abs().sum(1, keepdim=True),
                       (qn + q_star).abs().sum(1, keepdim=True))
    lt = (t - t_star).abs().sum(1, keepdim=True)
    per = lq * math.exp(BETA) + lt * math.exp(GAMMA)
    return (per * weights).sum() / weights.sum().clamp_min(1e-6)


def main():
    os.makedirs(OUT, exist_ok=True)
    g = torch.Generator().manual_seed(7)
    w32 = make_weights(g)
    query = torch.randn(B, 3, H, W, generator=g)
    nn = torch.randn(B, 3, H, W, generator=g)
    t_star = 3.0 * torch.randn(B, 3, generator=g)
    q_star = torch.randn(B, 4, generator=g)
    q_star = q_star / q_star.norm(dim=1, keepdim=True)
    weights = torch.tensor([[1.0], [1.0], [0.5]])
    stat_keys = [k for k in w32 if k.endswith("running_mean") or k.endswith("running_var")]
    params = {k: v.double().clone().requires_grad_(k != "gem.p")
              for k, v in w32.items() if k not in stat_keys}
    stats = {k: w32[k].double().clone() for k in stat_keys}
    w = dict(params)
    t, q = forward(w, stats, query.double(), nn.double())
    loss = pose_loss(t, q, t_star.double(), q_star.double(), weights.double())
    trainable = [v for k, v in params.items() if v.requires_grad]
    opt = torch.optim.Adam(trainable, lr=LR, betas=(0.9, 0.999), eps=1e-5)
    opt.zero_grad()
    loss.backward()
    opt.step()
    out = {f"before.{k}": v.contiguous() for k, v in w32.items()}
    for k, v in params.items():
        out[f"after.{k}"] = v.detach().float().contiguous()
    for k, v in stats.items():
        out[f"after.{k}"] = v.float().contiguous()
    for name, v in BIASED.items():
        out[f"after_biased_var.{name}.running_var"] = v.float().contiguous()
    out.update({"query": query, "nn": nn, "t_star": t_star, "q_star": q_star,
                "weights": weights, "loss": loss.detach().float().reshape(1)})
    save_file(out, os.path.join(OUT, "step.safetensors"))
    print("loss", loss.item(), "tensors", len(w32))


if __name__ == "__main__":
    main()
