#!/usr/bin/env python3
"""Build the tiny torchvision-layout ResNet fixtures used by reloc-model's import test.

Writes into crates/reloc-model/tests/fixtures/:
  tiny_resnet.safetensors / tiny_resnet.pth   BasicBlock ResNet, blocks [1,1,1,1], stem 4,
                                              planes 4/8/16/32 (width 1/16), fc to 10 classes
  tiny_bottleneck.safetensors                 Bottleneck ResNet, blocks [1,1,1,1], stem 2,
                                              planes 2/4/8/16 (width 1/32, 64-d embedding)
  tiny_resnet_io.safetensors                  input [2,3,32,48] and, per model, the expected
                                              layer4 feature map and pooled embedding

The modules mirror torchvision.models.resnet (same code path, same state-dict names, including
`fc.*` and `bnX.num_batches_tracked`, which the Rust loader must drop); torchvision itself hard-
codes 64 stem channels, so it cannot build such small widths. Weights are random with a fixed
seed, BatchNorm running statistics and affine parameters are randomised (non-trivial), and the
reference outputs are computed in eval mode in float64 from the float32 weights.

Usage: python3 tools/make_resnet_fixture.py   (needs torch, safetensors; not needed by tests)
"""
import os

import torch
import torch.nn as nn
from safetensors.torch import save_file

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "crates", "reloc-model",
                   "tests", "fixtures")


def conv3x3(cin, cout, stride=1):
    return nn.Conv2d(cin, cout, kernel_size=3, stride=stride, padding=1, bias=False)


def conv1x1(cin, cout, stride=1):
    return nn.Conv2d(cin, cout, kernel_size=1, stride=stride, bias=False)


class BasicBlock(nn.Module):  # torchvision.models.resnet.BasicBlock
    expansion = 1

    def __init__(self, inplanes, planes, stride=1, downsample=None):
        super().__init__()
        self.conv1 = conv3x3(inplanes, planes, stride)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = conv3x3(planes, planes)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample

    def forward(self, x):
        identity = x
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        if self.downsample is not None:
            identity = self.downsample(x)
        return self.relu(out + identity)


class Bottleneck(nn.Module):  # torchvision.models.resnet.Bottleneck (stride on conv2)
    expansion = 4

    def __init__(self, inplanes, planes, stride=1, downsample=None):
        super().__init__()
        self.conv1 = conv1x1(inplanes, planes)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = conv3x3(planes, planes, stride)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = conv1x1(planes, planes * self.expansion)
        self.bn3 = nn.BatchNorm2d(planes * self.expansion)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x):
        identity = x
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        if self.downsample is not None:
            identity = self.downsample(x)
        return self.relu(out + identity)


class ResNet(nn.Module):  # torchvision.models.resnet.ResNet with a configurable width
    def __init__(self, block, layers, stem, planes, num_classes=10):
        super().__init__()
        self.inplanes = stem
        self.conv1 = nn.Conv2d(3, stem, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(stem)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = self._make_layer(block, planes[0], layers[0])
        self.layer2 = self._make_layer(block, planes[1], layers[1], stride=2)
        self.layer3 = self._make_layer(block, planes[2], layers[2], stride=2)
        self.layer4 = self._make_layer(block, planes[3], layers[3], stride=2)
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.fc = nn.Linear(planes[3] * block.expansion, num_classes)

    def _make_layer(self, block, planes, blocks, stride=1):
        downsample = None
        if stride != 1 or self.inplanes != planes * block.expansion:
            downsample = nn.Sequential(
                conv1x1(self.inplanes, planes * block.expansion, stride),
                nn.BatchNorm2d(planes * block.expansion),
            )
        layers = [block(self.inplanes, planes, stride, downsample)]
        self.inplanes = planes * block.expansion
        for _ in range(1, blocks):
            layers.append(block(self.inplanes, planes))
        return nn.Sequential(*layers)

    def features(self, x):
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))

    def embed(self, x):
        return torch.flatten(self.avgpool(self.features(x)), 1)


def randomise(model, gen):
    """Random conv/linear weights (Kaiming-like scale) and non-trivial BatchNorm state."""
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.Conv2d):
                fan_in = m.weight[0].numel()
                m.weight.copy_(torch.randn(m.weight.shape, generator=gen) * (2.0 / fan_in) ** 0.5)
            elif isinstance(m, nn.BatchNorm2d):
                n = m.num_features
                m.weight.copy_(0.5 + torch.rand(n, generator=gen))
                m.bias.copy_(0.3 + 0.2 * torch.randn(n, generator=gen))
                m.running_mean.copy_(0.3 * torch.randn(n, generator=gen))
                m.running_var.copy_(0.5 + 1.5 * torch.rand(n, generator=gen))
                m.num_batches_tracked.fill_(17)
            elif isinstance(m, nn.Linear):
                m.weight.copy_(0.1 * torch.randn(m.weight.shape, generator=gen))
                m.bias.copy_(0.1 * torch.randn(m.bias.shape, generator=gen))


def main():
    os.makedirs(OUT, exist_ok=True)
    gen = torch.Generator().manual_seed(20220103)
    x = torch.randn((2, 3, 32, 48), generator=gen)
    io = {"input": x.contiguous()}
    models = {
        "tiny_resnet": ResNet(BasicBlock, [1, 1, 1, 1], 4, [4, 8, 16, 32]),
        "tiny_bottleneck": ResNet(Bottleneck, [1, 1, 1, 1], 2, [2, 4, 8, 16]),
    }
    for name, model in models.items():
        randomise(model, gen)
        model.eval()
        sd = {k: v.contiguous() for k, v in model.state_dict().items()}
        save_file(sd, os.path.join(OUT, f"{name}.safetensors"))
        if name == "tiny_resnet":
            torch.save(sd, os.path.join(OUT, f"{name}.pth"))
        ref = ResNet(*{
            "tiny_resnet": (BasicBlock, [1, 1, 1, 1], 4, [4, 8, 16, 32]),
            "tiny_bottleneck": (Bottleneck, [1, 1, 1, 1], 2, [2, 4, 8, 16]),
        }[name])
        ref.load_state_dict(model.state_dict())
        ref = ref.double().eval()
        with torch.no_grad():
            feats = ref.features(x.double())
            emb = ref.embed(x.double())
        io[f"{name}.features"] = feats.float().contiguous()
        io[f"{name}.embedding"] = emb.float().contiguous()
        print(name, "features", tuple(feats.shape), "embedding", tuple(emb.shape),
              "emb range", float(emb.min()), float(emb.max()))
    save_file(io, os.path.join(OUT, "tiny_resnet_io.safetensors"))
    for f in sorted(os.listdir(OUT)):
        print(f, os.path.getsize(os.path.join(OUT, f)), "bytes")


if __name__ == "__main__":
    main()
