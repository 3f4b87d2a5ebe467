"""Noise group: per-episode image noise (Gaussian pixels, brightness, contrast, colour gains).

Nothing in the model changes; the env builds an :class:`ImageNoise` from the sampled params and applies
it to every actor frame.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from robo_asym.randomisation.group import RandomisationGroup
from robo_asym.randomisation.params import Range


class NoiseGroup(RandomisationGroup):
    """Params: ``{"std", "brightness", "contrast", "gains" (3,)}``, the input of :class:`ImageNoise`."""

    name = "noise"
    sweep_factor = "noise"
    params = {
        "gaussian_std": Range(),
        "brightness": Range("signed"),
        "contrast": Range("log"),
        "colour": Range("log"),
    }

    def sample(self, spec: Mapping[str, Any], strength: float, rng: np.random.Generator) -> dict[str, Any]:
        p = self.params
        return {
            "std": p["gaussian_std"].draw(rng, spec["gaussian_std"], strength),
            "brightness": p["brightness"].draw(rng, spec["brightness"], strength),
            "contrast": p["contrast"].draw(rng, spec["contrast"], strength),
            "gains": p["colour"].draw_many(rng, spec["colour"], strength, 3),
        }

    def apply(self, params: dict[str, Any]) -> None:
        """Nothing to write: the env applies the noise to each frame."""

    def summary(self, params: dict[str, Any]) -> dict[str, float | str]:
        return {f"noise/{key}": params[key] for key in ("std", "brightness", "contrast")}


class ImageNoise:
    """One episode's image noise: brightness/contrast/colour jitter as a per-channel lookup table, plus
    Gaussian pixel noise that differs every frame.

    To keep the per-step cost at ~30 us instead of ~250 us (drawing 21k normals per 84x84 frame), the
    Gaussian noise of a frame is a random window into a per-episode bank of ``bank_frames`` frames of
    i.i.d. N(0, std^2) noise (rounded to integers); the window's offset is drawn each frame from the
    episode's generator.

    ``depth_level_m`` (a depth camera): the frame is a float (H, W) depth map in metres, before
    :func:`robo_asym.specs.encode_depth`, ``shape`` is (H, W), and the Gaussian noise is depth noise of ``std``
    levels of ``depth_level_m`` metres each (one level of the encoding's fine channel); brightness, contrast and
    colour do not apply, and holes (0 or non-finite) stay holes.
    """

    def __init__(self, noise: Mapping[str, Any], shape: tuple[int, ...], rng: np.random.Generator,
                 bank_frames: int = 8, *, depth_level_m: float | None = None) -> None:
        self.depth_level_m = depth_level_m
        self.lut = None
        if depth_level_m is None:
            levels = np.arange(256, dtype=np.float64)[:, None]
            mapped = ((levels - 128.0) * float(noise["contrast"]) + 128.0 + float(noise["brightness"])) * np.asarray(
                noise["gains"], dtype=np.float64
            )
            self.lut = np.clip(np.rint(mapped), 0, 255).astype(np.uint8).reshape(1, 256, 3)
        self.size = int(np.prod(shape))
        self.shape = shape
        self.std = float(noise["std"])
        self.bank = None
        if self.std > 0:
            self.bank = np.rint(rng.standard_normal(self.size * bank_frames) * self.std).astype(np.int16)

    def __call__(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        import cv2

        if image.shape != self.shape:
            raise ValueError(f"image shape {image.shape} != noise shape {self.shape}")
        if self.depth_level_m is not None:
            if self.bank is None:
                return image
            start = int(rng.integers(0, len(self.bank) - self.size + 1))
            noise = self.bank[start : start + self.size].reshape(self.shape) * np.float32(self.depth_level_m)
            hole = ~np.isfinite(image) | (image <= 0)
            return np.where(hole, image, image + noise).astype(np.float32)
        out = cv2.LUT(image, self.lut)
        if self.bank is None:
            return out
        start = int(rng.integers(0, len(self.bank) - self.size + 1))
        noisy = out.reshape(-1).astype(np.int16)
        noisy += self.bank[start : start + self.size]
        return np.clip(noisy, 0, 255).astype(np.uint8).reshape(self.shape)
