"""ResNet-18 map encoder (paper Sec. IV-C-1), defined here because torchvision does not install beside
torch 2.13 on these machines (README, Set up). Layout as He et al. 2016: a 7x7/2 stem, a 3x3/2 max-pool,
then four stages of two BasicBlocks, the last three halving the resolution."""

from __future__ import annotations

import torch
from torch import nn


def _norm(kind: str, channels: int) -> nn.Module:
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    # GroupNorm does not depend on the batch: no train/eval gap, any per-GPU batch size
    return nn.GroupNorm(8 if channels % 8 == 0 else 1, channels)


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with a residual connection (a 1x1 projection when the shape changes)."""

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1, norm: str = "batch"):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride, 1, bias=False)
        self.bn1 = _norm(norm, out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, 1, 1, bias=False)
        self.bn2 = _norm(norm, out_channels)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or in_channels != out_channels:
            self.shortcut = nn.Sequential(nn.Conv2d(in_channels, out_channels, 1, stride, bias=False),
                                          _norm(norm, out_channels))
        nn.init.zeros_(self.bn2.weight)  # each block starts as the identity: stabler early training

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = torch.relu(self.bn1(self.conv1(x)))
        return torch.relu(self.bn2(self.conv2(out)) + self.shortcut(x))


class ResNet18Encoder(nn.Module):
    """Map (B, C, H, W) -> feature vector (B, out_dim).

    The last feature map is average-pooled to ``pool x pool`` (1 = ResNet-18's global pooling) and
    flattened into a linear layer, so the vector still says *where* things are on the map.
    """

    def __init__(self, in_channels: int, widths: tuple[int, ...] = (64, 128, 256, 512), out_dim: int = 512,
                 pool: int = 1, norm: str = "batch"):
        super().__init__()
        self.stem = nn.Sequential(nn.Conv2d(in_channels, widths[0], 7, 2, 3, bias=False), _norm(norm, widths[0]),
                                  nn.ReLU(inplace=True), nn.MaxPool2d(3, 2, 1))
        stages, prev = [], widths[0]
        for i, w in enumerate(widths):
            stages.append(nn.Sequential(BasicBlock(prev, w, 1 if i == 0 else 2, norm), BasicBlock(w, w, 1, norm)))
            prev = w
        self.stages = nn.Sequential(*stages)
        self.pool = nn.AdaptiveAvgPool2d(pool)
        self.fc = nn.Linear(prev * pool * pool, out_dim)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(torch.flatten(self.pool(self.stages(self.stem(x))), 1))
