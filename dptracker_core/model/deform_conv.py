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
The sampling is ``grid_sample`` (an ONNX ``GridSample``, which OpenVINO and onnxruntime run
with optimised kernels; gathering the four corners by index became ``GatherElements``, which
OpenVINO runs in a slow reference kernel). Its coordinate normalisation round trip costs about
1e-6 px of float32 precision, far inside the reference tolerances.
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


def deform_conv2d(x: torch.Tensor, offset: torch.Tensor, weight: torch.Tensor,
                  bias: torch.Tensor | None = None, stride: int = 1, padding: int = 0,
                  dilation: int = 1) -> torch.Tensor:
    """Deformable convolution with torchvision's offset layout.

    ``offset`` is (N, 2*kh*kw, Ho, Wo) with (dy, dx) pairs per tap in row-major
    tap order, as ``torchvision.ops.deform_conv2d`` expects (one offset group).
    """
    n, _, height, width = x.shape
    kh, kw = weight.shape[-2:]
    ho, wo = offset.shape[-2:]
    offset = offset.reshape(n, kh, kw, 2, ho, wo)
    dy = offset[:, :, :, 0].permute(0, 3, 1, 4, 2).reshape(n, ho * kh, wo * kw)
    dx = offset[:, :, :, 1].permute(0, 3, 1, 4, 2).reshape(n, ho * kh, wo * kw)
    sample_y = _tap_grid(ho, kh, stride, padding, dilation, x.device, x.dtype)[None, :, None] + dy
    sample_x = _tap_grid(wo, kw, stride, padding, dilation, x.device, x.dtype)[None, None, :] + dx
    # align_corners=True maps -1/+1 to the centres of the first/last pixel, so pixel coordinate p
    # is 2p/(size-1) - 1; zero padding drops each out-of-image corner as torchvision does.
    grid = torch.stack([sample_x * (2.0 / (width - 1)) - 1, sample_y * (2.0 / (height - 1)) - 1], dim=-1)
    sampled = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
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
