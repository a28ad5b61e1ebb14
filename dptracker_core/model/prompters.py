"""The two prompters of DPTracker and the prompt-feature interaction (PFI) module.

State-dict names follow the official code (``illumination_prompter``,
``view_prompter``, ``illublock``/``viewblock``) so that its checkpoints load as they are.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .deform_conv import OffsetDeformConv2d


def _gaussian_kernel(size: int, sigma: float) -> torch.Tensor:
    coords = torch.arange(size, dtype=torch.float32) - (size - 1) / 2
    kernel = torch.exp(-0.5 * (coords[:, None] ** 2 + coords[None, :] ** 2) / sigma ** 2)
    return kernel / kernel.sum()


def _bilinear_kernel(size: int) -> torch.Tensor:
    factor = (size + 1) // 2
    centre = factor - 1 if size % 2 == 1 else factor - 0.5
    taps = 1 - torch.abs(torch.arange(size, dtype=torch.float32) - centre) / factor
    return torch.outer(taps, taps)


class BlurDownsample(nn.Module):
    """Learnable depthwise 5x5 stride-2 blur, initialised as a Gaussian."""

    def __init__(self, channels: int, kernel_size: int = 5, sigma: float = 1.0):
        super().__init__()
        self.conv = nn.Conv2d(channels, channels, kernel_size, stride=2, padding=kernel_size // 2,
                              groups=channels, bias=False)
        with torch.no_grad():
            self.conv.weight.copy_(_gaussian_kernel(kernel_size, sigma).expand_as(self.conv.weight))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(x)


class Upsample(nn.Module):
    """Learnable depthwise 2x transposed conv (kernel 4, stride 2, padding 1), initialised as
    bilinear upsampling.

    Computed in its polyphase form: output pixel (2m + a, 2n + b) takes a 2x2 subset of the kernel
    taps over input pixels m-1..m+1, so the transposed conv is one depthwise 3x3 conv producing the
    four phases as channels, then a pixel shuffle. The same sums of products as
    ``conv_transpose2d``, but a convolution that runtimes execute fast in bf16 (OpenVINO's bf16
    transposed-conv kernel took 3 ms of T's 25 ms frame, the grouped conv 0.3 ms).
    """

    def __init__(self, channels: int, kernel_size: int = 4, stride: int = 2):
        super().__init__()
        if (kernel_size, stride) != (4, 2):
            raise ValueError("Upsample's polyphase form is written for kernel 4, stride 2 (the pyramid's)")
        self.conv_transpose = nn.ConvTranspose2d(channels, channels, kernel_size, stride=stride,
                                                 padding=(kernel_size - stride) // 2,
                                                 groups=channels, bias=False)
        with torch.no_grad():
            self.conv_transpose.weight.copy_(_bilinear_kernel(kernel_size).expand_as(self.conv_transpose.weight))

    def phase_kernels(self) -> torch.Tensor:
        """(4C, 1, 3, 3): for phase (a, b), channel c at 4c + 2a + b (pixel_shuffle's order)."""
        weight = self.conv_transpose.weight[:, 0]            # (C, 4, 4), tap k of output o = 2i + k - 1
        channels = weight.shape[0]
        kernels = weight.new_zeros(channels, 2, 2, 3, 3)
        # Even outputs take taps (3, 1) over inputs (m-1, m); odd outputs taps (2, 0) over (m, m+1).
        taps = {0: ((0, 3), (1, 1)), 1: ((1, 2), (2, 0))}     # phase -> ((padded offset, tap), ...)
        for a in (0, 1):
            for b in (0, 1):
                for row, tap_y in taps[a]:
                    for col, tap_x in taps[b]:
                        kernels[:, a, b, row, col] = weight[:, tap_y, tap_x]
        return kernels.reshape(channels * 4, 1, 3, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        phases = F.conv2d(F.pad(x, (1, 1, 1, 1)), self.phase_kernels(), groups=x.shape[1])
        return F.pixel_shuffle(phases, 2)


class GaussianPyramid(nn.Module):
    def __init__(self, channels: int, levels: int):
        super().__init__()
        self.blur_downsample_layers = nn.ModuleList(BlurDownsample(channels) for _ in range(levels - 1))

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        levels = [image]
        for down in self.blur_downsample_layers:
            levels.append(down(levels[-1]))
        return levels


class LaplacianPyramid(nn.Module):
    def __init__(self, channels: int, levels: int):
        super().__init__()
        self.upsample_layers = nn.ModuleList(Upsample(channels) for _ in range(levels - 1))

    def forward(self, gaussian: list[torch.Tensor]) -> list[torch.Tensor]:
        detail = [fine - up(coarse) for fine, coarse, up in zip(gaussian[:-1], gaussian[1:], self.upsample_layers, strict=True)]
        return detail + [gaussian[-1]]


class LearnablePyramid(nn.Module):
    def __init__(self, channels: int, levels: int):
        super().__init__()
        self.gaussian_pyramid = GaussianPyramid(channels, levels)
        self.laplacian_pyramid = LaplacianPyramid(channels, levels)

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        return self.laplacian_pyramid(self.gaussian_pyramid(image))


class IlluminationPrompter(nn.Module):
    """Pyramid illumination prompter (PIP).

    A learnable Laplacian pyramid splits the image into band-pass levels; level i
    is projected by a conv with kernel = stride = patch/2**i, so every level lands
    on the same token grid, and the levels are concatenated along channels
    (D/levels channels each, the remainder going to the coarsest level).
    """

    def __init__(self, embed_dim: int, patch_size: int = 16, levels: int = 3, in_chans: int = 3):
        super().__init__()
        self.pyramid = LearnablePyramid(in_chans, levels)
        per_level = embed_dim // levels
        widths = [per_level] * (levels - 1) + [embed_dim - per_level * (levels - 1)]
        self.proj = nn.ModuleList(
            nn.Conv2d(in_chans, width, kernel_size=patch_size >> i, stride=patch_size >> i)
            for i, width in enumerate(widths))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        bands = [proj(level) for proj, level in zip(self.proj, self.pyramid(image), strict=True)]
        return torch.cat(bands, dim=1).flatten(2).transpose(1, 2)


class ViewPrompter(nn.Module):
    """Dynamic viewpoint prompter (DVP): conv 4/4, BN, LeakyReLU, deformable conv 4/4, BN, LeakyReLU."""

    def __init__(self, embed_dim: int, reduced_dim: int, in_chans: int = 3):
        super().__init__()
        self.proj = nn.Sequential(
            nn.Conv2d(in_chans, reduced_dim, kernel_size=4, stride=4),
            nn.BatchNorm2d(reduced_dim),
            nn.LeakyReLU(),
            OffsetDeformConv2d(reduced_dim, embed_dim, kernel_size=4, stride=4),
            nn.BatchNorm2d(embed_dim),
            nn.LeakyReLU(),
        )

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.proj(image).flatten(2).transpose(1, 2)


class PromptFeatureInteraction(nn.Module):
    """PFI: exchanges information between the token stream ``x`` and a prompt stream ``p``.

    The paper writes F' = F + a*E_sim - b*E_dif. The official code, whose checkpoint
    layout this follows, stores four all-plus scalars instead: with
    ``E_dif = LN(MLP(x - p))`` and ``E_sim = LN(MLP(x + p))`` it updates
    ``x += w_x_oa*E_sim + w_x_om*E_dif`` and ``p += w_z_oa*E_sim + w_z_om*E_dif``;
    the paper's minus sign is absorbed in the learned sign of ``w_*_om``.
    Its LayerNorms keep torch's default eps (1e-5), unlike the ViT's 1e-6.
    """

    def __init__(self, dim: int, reduced_dim: int | None = None, dropout: float = 0.0):
        super().__init__()
        reduced_dim = reduced_dim or max(dim // 12, 64)
        self.weight_x_om = nn.Parameter(torch.tensor(1e-3))
        self.weight_z_om = nn.Parameter(torch.tensor(1e-3))
        self.weight_x_oa = nn.Parameter(torch.tensor(1e-3))
        self.weight_z_oa = nn.Parameter(torch.tensor(1e-3))
        self.proj_om = self._bottleneck(dim, reduced_dim, dropout)
        self.proj_oa = self._bottleneck(dim, reduced_dim, dropout)
        self.norm_om = nn.LayerNorm(dim)
        self.norm_oa = nn.LayerNorm(dim)

    @staticmethod
    def _bottleneck(dim: int, reduced_dim: int, dropout: float) -> nn.Sequential:
        return nn.Sequential(nn.Linear(dim, reduced_dim), nn.LeakyReLU(), nn.Dropout(dropout),
                             nn.Linear(reduced_dim, dim))

    def forward(self, x: torch.Tensor, prompt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        difference = self.norm_om(self.proj_om(x - prompt))
        agreement = self.norm_oa(self.proj_oa(x + prompt))
        x = x + self.weight_x_oa * agreement + self.weight_x_om * difference
        prompt = prompt + self.weight_z_oa * agreement + self.weight_z_om * difference
        return x, prompt
