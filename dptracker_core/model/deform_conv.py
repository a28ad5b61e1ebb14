"""Deformable convolution (v1, no modulation mask) in plain torch.

torchvision's ``deform_conv2d`` is what the official view prompter calls. It is
written again here, on purpose, so that the model needs no torchvision (whose PyPI
build does not import beside the CPU torch wheel) and exports to ONNX and OpenVINO,
which have no DeformConv kernel that both runtimes run.

Method: every output position (ho, wo) and kernel tap (i, j) samples the input at
``(ho*s - p + i*d + dy, wo*s - p + j*d + dx)`` by bilinear interpolation with zeros
outside, computed as torchvision computes it (corner weights from the fractional
part, each out-of-image corner contributing zero). The samples are laid out as a
``(Ho*kh, Wo*kw)`` image in which each output position owns a ``kh x kw`` tile, so a
plain convolution with kernel = stride = (kh, kw) over it is the deformable conv.
The corners are gathered by flat index rather than through ``grid_sample``, whose
coordinate normalisation round trip costs about 1e-6 px of float32 precision.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def _tap_grid(out_size: int, kernel: int, stride: int, padding: int, dilation: int,
              device, dtype) -> torch.Tensor:
    """Base sampling coordinate of each (output position, tap) along one axis."""
    out_pos = torch.arange(out_size, device=device, dtype=dtype) * stride - padding
    taps = torch.arange(kernel, device=device, dtype=dtype) * dilation
    return (out_pos[:, None] + taps[None, :]).reshape(-1)


def bilinear_sample(image: torch.Tensor, sample_y: torch.Tensor, sample_x: torch.Tensor) -> torch.Tensor:
    """Sample (N, C, H, W) at pixel coordinates (N, h, w) each; zero outside the image."""
    n, channels, height, width = image.shape
    flat = image.reshape(n, channels, height * width)
    floor_y, floor_x = torch.floor(sample_y), torch.floor(sample_x)
    frac_y, frac_x = sample_y - floor_y, sample_x - floor_x
    # Integer pixel indices, so that reduced-precision inference cannot round them.
    y0, x0 = floor_y.to(torch.int64), floor_x.to(torch.int64)
    out = None
    for dy, weight_y in ((0, 1 - frac_y), (1, frac_y)):
        for dx, weight_x in ((0, 1 - frac_x), (1, frac_x)):
            yy, xx = y0 + dy, x0 + dx
            inside = (yy >= 0) & (yy <= height - 1) & (xx >= 0) & (xx <= width - 1)
            index = (yy.clamp(0, height - 1) * width + xx.clamp(0, width - 1)).reshape(n, 1, -1)
            corner = flat.gather(2, index.expand(-1, channels, -1)).reshape(n, channels, *sample_y.shape[1:])
            term = (weight_y * weight_x * inside.to(image.dtype)).unsqueeze(1) * corner
            out = term if out is None else out + term
    return out


def deform_conv2d(x: torch.Tensor, offset: torch.Tensor, weight: torch.Tensor,
                  bias: torch.Tensor | None = None, stride: int = 1, padding: int = 0,
                  dilation: int = 1) -> torch.Tensor:
    """Deformable convolution with torchvision's offset layout.

    ``offset`` is (N, 2*kh*kw, Ho, Wo) with (dy, dx) pairs per tap in row-major
    tap order, as ``torchvision.ops.deform_conv2d`` expects (one offset group).
    """
    n = x.shape[0]
    kh, kw = weight.shape[-2:]
    ho, wo = offset.shape[-2:]
    offset = offset.reshape(n, kh, kw, 2, ho, wo)
    dy = offset[:, :, :, 0].permute(0, 3, 1, 4, 2).reshape(n, ho * kh, wo * kw)
    dx = offset[:, :, :, 1].permute(0, 3, 1, 4, 2).reshape(n, ho * kh, wo * kw)
    base_y = _tap_grid(ho, kh, stride, padding, dilation, x.device, x.dtype)
    base_x = _tap_grid(wo, kw, stride, padding, dilation, x.device, x.dtype)
    sampled = bilinear_sample(x, base_y[None, :, None] + dy, base_x[None, None, :] + dx)
    return F.conv2d(sampled, weight, bias, stride=(kh, kw))


class DeformConv2d(nn.Module):
    """Parameter holder with torchvision's ``DeformConv2d`` state-dict layout."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1,
                 padding: int = 0, dilation: int = 1):
        super().__init__()
        self.stride, self.padding, self.dilation = stride, padding, dilation
        self.weight = nn.Parameter(torch.empty(out_channels, in_channels, kernel_size, kernel_size))
        self.bias = nn.Parameter(torch.empty(out_channels))
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        nn.init.zeros_(self.bias)

    def forward(self, x: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
        return deform_conv2d(x, offset, self.weight, self.bias, self.stride, self.padding, self.dilation)


class OffsetDeformConv2d(nn.Module):
    """A deformable conv whose offsets come from a plain conv over the same input."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1,
                 padding: int = 0):
        super().__init__()
        self.offset_conv = nn.Conv2d(in_channels, 2 * kernel_size * kernel_size, kernel_size,
                                     stride=stride, padding=padding)
        self.deform_conv = DeformConv2d(in_channels, out_channels, kernel_size, stride, padding)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.deform_conv(x, self.offset_conv(x))
