"""Procedural texture families and colour sampling (numpy only, randomness from the caller's generator)."""

from __future__ import annotations

import colorsys
from collections.abc import Sequence

import cv2
import numpy as np

#: The procedural families :func:`make_texture` draws.
TEXTURE_FAMILIES: tuple[str, ...] = ("solid", "checker", "gradient", "noise", "stripes")


def sample_colour(
    rng: np.random.Generator,
    hues: Sequence[Sequence[float]],
    saturation: Sequence[float],
    value: Sequence[float],
) -> np.ndarray:
    """An RGB colour in [0, 1]^3 whose hue lies in one of ``hues`` (intervals chosen by length)."""
    widths = np.array([hi - lo for lo, hi in hues], dtype=np.float64)
    probs = widths / widths.sum() if widths.sum() > 0 else np.full(len(hues), 1.0 / len(hues))
    lo, hi = hues[int(rng.choice(len(hues), p=probs))]
    h = rng.uniform(lo, hi)
    s = rng.uniform(*saturation)
    v = rng.uniform(*value)
    return np.array(colorsys.hsv_to_rgb(h, s, v), dtype=np.float64)


def _blend(mask: np.ndarray, c1: np.ndarray, c2: np.ndarray) -> np.ndarray:
    """mask (H, W) in [0, 1] -> (H, W, 3) float in [0, 1]."""
    m = mask[..., None]
    return (1.0 - m) * c1 + m * c2


def make_texture(
    family: str, height: int, width: int, c1: np.ndarray, c2: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """A (height, width, 3) uint8 texture of one family.

    - ``solid``: one colour;
    - ``checker``: two colours in square cells (2 to 8 per side);
    - ``gradient``: a linear ramp between two colours in a random direction;
    - ``noise``: smooth value noise (a random coarse grid upsampled bilinearly);
    - ``stripes``: two-colour stripes of random width and angle.
    """
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    if family == "solid":
        img = np.broadcast_to(c1, (height, width, 3))
    elif family == "checker":
        n = int(rng.integers(2, 9))
        cell = max(1, width // n)
        mask = ((xx // cell + yy // cell) % 2).astype(np.float64)
        img = _blend(mask, c1, c2)
    elif family == "gradient":
        theta = rng.uniform(0.0, 2.0 * np.pi)
        proj = np.cos(theta) * xx / max(width - 1, 1) + np.sin(theta) * yy / max(height - 1, 1)
        mask = (proj - proj.min()) / max(np.ptp(proj), 1e-9)
        img = _blend(mask, c1, c2)
    elif family == "noise":
        g = int(rng.integers(3, 12))
        coarse = rng.random((g, g), dtype=np.float64).astype(np.float32)
        mask = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_LINEAR).astype(np.float64)
        img = _blend(mask, c1, c2)
    elif family == "stripes":
        theta = rng.uniform(0.0, np.pi)
        period = rng.uniform(4.0, 16.0)
        proj = np.cos(theta) * xx + np.sin(theta) * yy
        mask = ((proj // (period / 2.0)) % 2).astype(np.float64)
        img = _blend(mask, c1, c2)
    else:
        raise ValueError(f"unknown texture family {family!r}; valid: {list(TEXTURE_FAMILIES)}")
    return np.clip(np.rint(np.asarray(img) * 255.0), 0, 255).astype(np.uint8)
