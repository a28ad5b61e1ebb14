"""Night from day: a camera-physics low-light rendering of daylight images.

A day photograph is treated as scene reflectance under daylight. Night is rendered in linear
light: the sRGB image is linearised, lit by a dim, coloured illumination (sodium or LED street
lights, moonlight) that falls off across the scene, given emissive point lights with glare, and
then recorded by a small sensor: photon shot noise and read noise in linear space, the camera's
auto-gain amplifying both, gamma encoding, lens blur and JPEG re-compression. Dusk is the same
with more light; day keeps the image and only re-encodes it.

The illumination and glare maps are made by the caller in frame coordinates (the scene
generator warps them with its camera), so lights stay fixed in the scene while the camera moves.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# Light colours (linear RGB, normalised to a maximum of 1).
LIGHT_COLOURS = {
    "sodium": (1.0, 0.62, 0.26),
    "led": (0.86, 0.93, 1.0),
    "halogen": (1.0, 0.83, 0.6),
    "moon": (0.62, 0.72, 1.0),
}

_SRGB_TO_LINEAR = ((np.arange(256, dtype=np.float32) / 255.0) ** 2.2).astype(np.float32)
_ENCODE_LEVELS = 4096
_LINEAR_TO_SRGB = np.clip(np.round((np.arange(_ENCODE_LEVELS, dtype=np.float32) / (_ENCODE_LEVELS - 1))
                                   ** (1 / 2.2) * 255), 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class LowLightParams:
    """How one sequence is lit and recorded (noise is drawn anew for every frame)."""

    level: str                      # "day", "dusk" or "night"
    cast: tuple[float, float, float] = (1.0, 1.0, 1.0)   # colour of the dominant light
    ambient: float = 1.0            # illumination where no light pool reaches (x scene reflectance)
    photons_at_white: float = 1e6   # photo-electrons of a white surface after exposure: shot noise
    read_noise: float = 0.0         # electrons, Gaussian
    target_mean: float = 0.0        # auto-exposure: mean linear brightness after the gain (0: no gain)
    blur_sigma: float = 0.0         # lens/defocus blur in pixels
    jpeg_quality: int = 95


def sample_params(rng: np.random.Generator, level: str) -> LowLightParams:
    """Random lighting and sensor settings of one sequence at a light level."""
    quality = int(rng.integers(35, 96))
    if level == "day":
        return LowLightParams("day", photons_at_white=float(rng.uniform(3e3, 3e4)), read_noise=float(rng.uniform(0, 3)),
                              blur_sigma=float(rng.choice([0.0, rng.uniform(0.3, 1.0)])), jpeg_quality=quality)
    colour = LIGHT_COLOURS[str(rng.choice(list(LIGHT_COLOURS), p=[0.4, 0.3, 0.15, 0.15]))]
    if level == "dusk":
        blend = rng.uniform(0.3, 0.8)   # daylight still mixes in
        cast = tuple(float(blend * c + (1 - blend) * 0.95) for c in colour)
        return LowLightParams("dusk", cast=cast, ambient=float(rng.uniform(0.3, 0.8)),
                              photons_at_white=float(rng.uniform(300, 3000)), read_noise=float(rng.uniform(1, 5)),
                              target_mean=float(rng.uniform(0.04, 0.15)), blur_sigma=float(rng.uniform(0, 1.0)),
                              jpeg_quality=quality)
    if level != "night":
        raise ValueError(f"light level must be day, dusk or night, got {level!r}")
    return LowLightParams("night", cast=colour, ambient=float(np.exp(rng.uniform(np.log(0.02), np.log(0.35)))),
                          photons_at_white=float(np.exp(rng.uniform(np.log(25), np.log(600)))),
                          read_noise=float(rng.uniform(1.5, 8)), target_mean=float(rng.uniform(0.008, 0.06)),
                          blur_sigma=float(rng.uniform(0, 1.5)), jpeg_quality=quality)


def light_pools(shape: tuple[int, int], centres: np.ndarray, radii: np.ndarray, strengths: np.ndarray,
                ambient: float) -> np.ndarray:
    """Illumination map (H, W) float32: ambient plus Gaussian pools of light."""
    height, width = shape
    y, x = np.mgrid[:height, :width].astype(np.float32)
    light = np.full(shape, ambient, np.float32)
    for (cx, cy), radius, strength in zip(centres, radii, strengths, strict=True):
        light += strength * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * radius ** 2))
    return light


def render(image: np.ndarray, params: LowLightParams, rng: np.random.Generator,
           illumination: np.ndarray | None = None, glare: np.ndarray | None = None) -> np.ndarray:
    """`image` (H, W, 3) uint8 sRGB as the camera records it at `params`' light level.

    `illumination` (H, W) multiplies the reflectance (night and dusk); `glare` (H, W, 3) is
    emitted light added before the sensor, in units of a white surface under the ambient light.
    """
    if params.level == "day":
        linear = _SRGB_TO_LINEAR[image]
    else:
        light = np.float32(params.ambient) if illumination is None else illumination[..., None]
        linear = _SRGB_TO_LINEAR[image] * (light * np.asarray(params.cast, np.float32))
        if glare is not None:
            linear += glare * np.float32(params.ambient)
    signal = linear * np.float32(params.photons_at_white)
    # Shot noise (Poisson, as a Gaussian of variance = signal) and read noise, in electrons.
    noisy = signal + rng.standard_normal(signal.shape, dtype=np.float32) * np.sqrt(signal + params.read_noise ** 2)
    noisy *= np.float32(1.0 / params.photons_at_white)
    if params.target_mean > 0:   # auto-exposure: the camera's gain amplifies signal and noise alike
        noisy *= np.float32(params.target_mean / max(float(linear.mean()), 1e-6))
    codes = np.clip(noisy * (_ENCODE_LEVELS - 1), 0, _ENCODE_LEVELS - 1).astype(np.int32)
    encoded = _LINEAR_TO_SRGB[codes]
    if params.blur_sigma > 0.2:
        encoded = cv2.GaussianBlur(encoded, (0, 0), params.blur_sigma)
    return recompress(encoded, params.jpeg_quality)


def recompress(image: np.ndarray, quality: int) -> np.ndarray:
    """JPEG round trip of an RGB image at `quality` (a camera's or a video link's compression)."""
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return cv2.cvtColor(cv2.imdecode(data, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
