"""PyTorch reference of the paper's relative pose regression model.

"Reassessing the Limitations of CNN Methods for Camera Pose Regression", supplementary
"Detailed architecture", matched to the Rust `paper` config
(crates/reloc-model/src/{model.rs,rpr.rs,backbone.rs}, crates/reloc-train/src/loss.rs):

* backbone: torchvision ResNet-34 (weights=None, random init), global average pooling
  -> 512-d per image. Both images of a pair go through the backbone in ONE batch of 2B
  images (queries first, then NNs), as `RelativePoseModel::forward` does, so BatchNorm in
  training sees both;
* pre-processing `[Linear(512,2048), ReLU, BatchNorm1d(2048), Linear(2048,512)]`, one module
  shared by query and NN, applied to the stacked [2B, 512] batch;
* learnt positional encoding nn.Embedding(2, 128) (query = 0, NN = 1) concatenated to each
  embedding -> 640-d tokens;
* nn.TransformerEncoder: 6 layers, d_model 640, 8 heads (80-d each: the paper's "128-d heads"
  do not fit d_model 640 with standard multi-head attention; the Rust code does the same),
  dim_feedforward 2048, dropout 0.1, ReLU, post-norm (norm_first=False), batch_first=True;
* output at the NN token -> translation `[Linear(640,640), ReLU, Linear(640,3)]` and
  quaternion `[Linear(640,640), ReLU, Linear(640,4)]` (unnormalised).

Loss (paper Eq. 3, as `pose_loss` in Rust): per sample
`min(|q - q*|_1, |q + q*|_1) * exp(beta) + |t - t*|_1 * exp(gamma)` with q normalised,
averaged over the batch. The `min` over q* and -q* is the Rust code's handling of the
quaternion sign ambiguity (pass `sign_invariant=False` for the plain paper formula).
"""

from __future__ import annotations

import math

import torch
from torch import nn
import torchvision


class PreProcessing(nn.Module):
    """`[Linear(c, h), ReLU, BatchNorm1d(h), Linear(h, c)]`: [N, C] -> [N, C]."""

    def __init__(self, embed_dim: int = 512, hidden: int = 2048):
        super().__init__()
        self.linear1 = nn.Linear(embed_dim, hidden)
        self.relu = nn.ReLU()
        self.bn = nn.BatchNorm1d(hidden)
        self.linear2 = nn.Linear(hidden, embed_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.linear2(self.bn(self.relu(self.linear1(x))))


class Regressor(nn.Module):
    """`[Linear(d, h), ReLU, Linear(h, out)]`."""

    def __init__(self, d_in: int, hidden: int, d_out: int):
        super().__init__()
        self.linear1 = nn.Linear(d_in, hidden)
        self.relu = nn.ReLU()
        self.linear2 = nn.Linear(hidden, d_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.linear2(self.relu(self.linear1(x)))


class RprTransformer(nn.Module):
    """The Relative Pose Regression Transformer (Rust `RprConfig::paper()`)."""

    def __init__(
        self,
        embed_dim: int = 512,
        pre_hidden: int = 2048,
        pos_dim: int = 128,
        layers: int = 6,
        heads: int = 8,
        ff_dim: int = 2048,
        dropout: float = 0.1,
        head_hidden: int = 640,
    ):
        super().__init__()
        d = embed_dim + pos_dim
        if d % heads != 0:
            raise ValueError(f"d_model {d} not divisible by heads {heads}")
        self.pre = PreProcessing(embed_dim, pre_hidden)
        self.pos_encoding = nn.Embedding(2, pos_dim)
        layer = nn.TransformerEncoderLayer(
            d_model=d,
            nhead=heads,
            dim_feedforward=ff_dim,
            dropout=dropout,
            activation="relu",
            layer_norm_eps=1e-5,
            batch_first=True,
            norm_first=False,
        )
        # enable_nested_tensor only matters for padding masks (none here); off to avoid the
        # warning and keep the plain code path.
        self.encoder = nn.TransformerEncoder(layer, num_layers=layers, enable_nested_tensor=False)
        self.translation = Regressor(d, head_hidden, 3)
        self.rotation = Regressor(d, head_hidden, 4)

    def forward(self, query: torch.Tensor, nn_emb: torch.Tensor):
        """`query [B, C]`, `nn [B, C]` -> `(t [B, 3], q [B, 4])`."""
        return self.forward_stacked(torch.cat([query, nn_emb], 0))

    def forward_stacked(self, both: torch.Tensor):
        """`[2B, C]` stacked as (queries, then NNs) -> `(t [B, 3], q [B, 4])`."""
        n, c = both.shape
        assert n % 2 == 0, f"forward_stacked needs [2B, C] rows, got {n}"
        b = n // 2
        x = self.pre(both)  # [2B, C]
        x = x.reshape(2, b, c).transpose(0, 1)  # [B, 2, C]: (query, NN) per pair
        ids = torch.arange(2, device=both.device).unsqueeze(0).expand(b, 2)  # [B, 2]
        pos = self.pos_encoding(ids)  # [B, 2, P]
        tokens = torch.cat([x, pos], 2)  # [B, 2, C + P]
        out = self.encoder(tokens)  # [B, 2, D]
        nn_out = out[:, 1]  # [B, D]: NN position
        return self.translation(nn_out), self.rotation(nn_out)


def resnet34_backbone() -> nn.Module:
    """torchvision ResNet-34, random init, classifier removed: [B,3,H,W] -> [B,512] (GAP)."""
    net = torchvision.models.resnet34(weights=None)
    net.fc = nn.Identity()  # torchvision's avgpool is AdaptiveAvgPool2d(1) = global average
    return net


class RelativePoseModel(nn.Module):
    """ResNet-34 + RPR Transformer (Rust `ModelConfig::paper()`)."""

    def __init__(self):
        super().__init__()
        self.backbone = resnet34_backbone()
        self.head = RprTransformer()

    def forward(self, query_images: torch.Tensor, nn_images: torch.Tensor):
        """`[B,3,H,W]` x2 -> `(t [B,3], q [B,4])`; one backbone pass over `[2B,3,H,W]`."""
        images = torch.cat([query_images, nn_images], 0)  # [2B, 3, H, W]
        emb = self.backbone(images)  # [2B, 512]
        return self.head.forward_stacked(emb)


def normalise_quaternion(q: torch.Tensor) -> torch.Tensor:
    return q / q.norm(dim=1, keepdim=True).clamp_min(1e-8)


def pose_loss(
    t: torch.Tensor,
    q: torch.Tensor,
    t_star: torch.Tensor,
    q_star: torch.Tensor,
    beta: float = 3.0,
    gamma: float = 0.0,
    sign_invariant: bool = True,
) -> torch.Tensor:
    """Paper Eq. 3 averaged over the batch (see module docstring)."""
    qn = normalise_quaternion(q)
    lq = (qn - q_star).abs().sum(1)
    if sign_invariant:
        lq = torch.minimum(lq, (qn + q_star).abs().sum(1))
    lt = (t - t_star).abs().sum(1)
    return (lq * math.exp(beta) + lt * math.exp(gamma)).mean()


if __name__ == "__main__":
    m = RelativePoseModel()
    print("parameters:", sum(p.numel() for p in m.parameters()))
    print("backbone:", sum(p.numel() for p in m.backbone.parameters()))
    print("head:", sum(p.numel() for p in m.head.parameters()))
