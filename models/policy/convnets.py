"""Plain-torch networks for the adapter backbones, with torchvision / timm parameter names.

torchvision cannot be installed beside torch 2.13 here, so the architectures the R3M, VIP,
ResNet-3D and VC-1 checkpoints were saved from are written out: a ResNet-50 (torchvision
`resnet50` names: `conv1`, `bn1`, `layer1.0.conv1` ...), an R3D-18 (torchvision
`video.r3d_18` names: `stem.0`, `layer1.0.conv1.0` ...) and a 2D ViT with a class token
(timm / MAE names: `cls_token`, `pos_embed`, `patch_embed.proj`, `blocks.{i}...`, `norm`).
Each returns its last feature map as tokens (B, N, C).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from embodiswap.models.policy.vjepa import Block, sincos_1d


class Bottleneck(nn.Module):
    """The ResNet-50 bottleneck block (1x1, 3x3 with the stride, 1x1 to 4x width)."""

    expansion = 4

    def __init__(self, inplanes: int, planes: int, stride: int = 1):
        super().__init__()
        out = planes * self.expansion
        self.conv1 = nn.Conv2d(inplanes, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, out, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = None
        if stride != 1 or inplanes != out:
            self.downsample = nn.Sequential(nn.Conv2d(inplanes, out, 1, stride=stride, bias=False), nn.BatchNorm2d(out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.relu(self.bn2(self.conv2(y)))
        return self.relu(self.bn3(self.conv3(y)) + identity)


class ResNet50(nn.Module):
    """ResNet-50 trunk; `forward` gives the layer4 map as tokens (B, (H/32) * (W/32), 2048)."""

    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        inplanes, layers = 64, []
        for planes, blocks, stride in ((64, 3, 1), (128, 4, 2), (256, 6, 2), (512, 3, 2)):
            mods = []
            for i in range(blocks):
                mods.append(Bottleneck(inplanes, planes, stride if i == 0 else 1))
                inplanes = planes * 4
            layers.append(nn.Sequential(*mods))
        self.layer1, self.layer2, self.layer3, self.layer4 = layers
        self.out_dim = 2048
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))  # (B, 2048, h, w)
        return x.flatten(2).transpose(1, 2)


def _conv_bn_relu3d(cin: int, cout: int, stride: int, relu: bool) -> nn.Sequential:
    mods = [nn.Conv3d(cin, cout, 3, stride=stride, padding=1, bias=False), nn.BatchNorm3d(cout)]
    return nn.Sequential(*mods, nn.ReLU(inplace=True)) if relu else nn.Sequential(*mods)


class BasicBlock3D(nn.Module):
    """The R3D basic block: two full 3x3x3 convolutions."""

    def __init__(self, inplanes: int, planes: int, stride: int = 1):
        super().__init__()
        self.conv1 = _conv_bn_relu3d(inplanes, planes, stride, relu=True)
        self.conv2 = _conv_bn_relu3d(planes, planes, 1, relu=False)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = None
        if stride != 1 or inplanes != planes:
            self.downsample = nn.Sequential(
                nn.Conv3d(inplanes, planes, 1, stride=stride, bias=False), nn.BatchNorm3d(planes)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        return self.relu(self.conv2(self.conv1(x)) + identity)


class R3D18(nn.Module):
    """ResNet-3D-18 trunk; `forward` on (B, 3, T, H, W) gives (B, T' * H' * W', 512) tokens."""

    def __init__(self):
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv3d(3, 64, (3, 7, 7), stride=(1, 2, 2), padding=(1, 3, 3), bias=False),
            nn.BatchNorm3d(64),
            nn.ReLU(inplace=True),
        )
        inplanes, layers = 64, []
        for planes, stride in ((64, 1), (128, 2), (256, 2), (512, 2)):
            layers.append(nn.Sequential(BasicBlock3D(inplanes, planes, stride), BasicBlock3D(planes, planes)))
            inplanes = planes
        self.layer1, self.layer2, self.layer3, self.layer4 = layers
        self.out_dim = 512

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.layer4(self.layer3(self.layer2(self.layer1(self.stem(x)))))  # (B, 512, t, h, w)
        return x.flatten(2).transpose(1, 2)


class ViT2D(nn.Module):
    """A ViT with a class token (MAE / VC-1 layout); `forward` gives the patch tokens (B, N, D)."""

    def __init__(self, img_size: int = 224, patch_size: int = 16, dim: int = 768, depth: int = 12, num_heads: int = 12):
        super().__init__()
        self.patch_embed = nn.Module()
        self.patch_embed.proj = nn.Conv2d(3, dim, patch_size, stride=patch_size)
        n = (img_size // patch_size) ** 2
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, n + 1, dim), requires_grad=False)
        g = img_size // patch_size
        h, w = np.meshgrid(np.arange(g), np.arange(g), indexing="ij")
        table = np.concatenate([sincos_1d(dim // 2, h), sincos_1d(dim // 2, w)], axis=1)
        self.pos_embed.data[0, 1:] = torch.from_numpy(table).float()
        self.blocks = nn.ModuleList(Block(dim, num_heads) for _ in range(depth))
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        self.out_dim = dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.patch_embed.proj(x).flatten(2).transpose(1, 2)  # (B, N, D)
        x = x + self.pos_embed[:, 1:]
        cls = self.cls_token + self.pos_embed[:, :1]
        x = torch.cat([cls.expand(x.shape[0], -1, -1), x], dim=1)
        for blk in self.blocks:
            x = blk(x)
        return self.norm(x)[:, 1:]
