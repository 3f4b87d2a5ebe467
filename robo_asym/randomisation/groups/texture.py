"""Texture group: procedural textures for the scene's texture slots, blended with the canonical pixels.

Edited ``tex_data`` reaches the image only once the texture is uploaded to the render context, so
``apply`` and ``restore`` upload every texture they write (through the env's renderer).
"""

from __future__ import annotations

import colorsys
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from robo_asym.randomisation.group import Binding, RandomisationGroup
from robo_asym.randomisation.params import Choices, Hues, Range
from robo_asym.randomisation.textures import TEXTURE_FAMILIES, make_texture, sample_colour

#: Split slot name -> MJCF texture name.
TEXTURE_SLOTS: dict[str, str] = {
    "table": "tex_table",
    "floor": "tex_floor",
    "object": "tex_object",
    "skybox": "tex_skybox",
    "robot_arm": "tex_robot_arm",
    "robot_body": "tex_robot_body",
}


@dataclass
class TextureParams:
    pixels: dict[int, np.ndarray]  # texture id -> (h, w, 3) uint8
    families: dict[str, str]  # slot -> family drawn
    hues: dict[str, float]  # slot -> hue of the family's first colour


class TextureGroup(RandomisationGroup):
    """Strength blends each slot from the canonical pixels (0) to the full procedural texture (>= 1)."""

    name = "texture"
    sweep_factor = "texture"
    params = {
        "slots": Choices(tuple(TEXTURE_SLOTS), "texture slot"),
        "families": Choices(TEXTURE_FAMILIES, "texture family"),
        "hues": Hues(),
        "saturation": Range(unit=True),
        "value": Range(unit=True),
    }
    fields = ("tex_data",)

    def __init__(self, model: mujoco.MjModel, binding: Binding) -> None:
        super().__init__(model, binding)
        self.uploader = binding.uploader
        self.texture_ids = {
            slot: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXTURE, name) for slot, name in TEXTURE_SLOTS.items()
        }
        missing = [s for s, i in self.texture_ids.items() if i < 0]
        if missing:
            raise ValueError(f"the model lacks texture slots {missing}")
        #: texture id -> its pixels' slice of ``tex_data``
        self.slices = {
            t: slice(int(model.tex_adr[t]), int(model.tex_adr[t] + model.tex_height[t] * model.tex_width[t] * 3))
            for t in self.texture_ids.values()
        }
        #: textures written since the last restore (restore writes back and uploads only these)
        self.dirty: set[int] = set()

    def sample(self, spec: Mapping[str, Any], strength: float, rng: np.random.Generator) -> TextureParams:
        m = self.model
        mix = min(1.0, strength)
        out = TextureParams(pixels={}, families={}, hues={})
        for slot in spec["slots"]:
            t = self.texture_ids[slot]
            h, w = int(m.tex_height[t]), int(m.tex_width[t])
            family = str(spec["families"][int(rng.integers(len(spec["families"])))])
            c1 = sample_colour(rng, spec["hues"], spec["saturation"], spec["value"])
            c2 = sample_colour(rng, spec["hues"], spec["saturation"], spec["value"])
            tex = make_texture(family, h, w, c1, c2, rng)
            if mix < 1.0:
                canon = self.defaults["tex_data"][self.slices[t]].reshape(h, w, 3).astype(np.float64)
                tex = np.clip(np.rint((1 - mix) * canon + mix * tex), 0, 255).astype(np.uint8)
            out.pixels[t] = tex
            out.families[slot] = family
            out.hues[slot] = float(colorsys.rgb_to_hsv(*[float(x) for x in c1])[0])
        return out

    def apply(self, params: TextureParams) -> None:
        for t, pixels in params.pixels.items():
            self.model.tex_data[self.slices[t]] = pixels.reshape(-1)
            self.dirty.add(t)
            if self.uploader is not None:
                self.uploader.upload_texture(t)

    def restore(self) -> None:
        for t in self.dirty:
            self.model.tex_data[self.slices[t]] = self.defaults["tex_data"][self.slices[t]]
            if self.uploader is not None:
                self.uploader.upload_texture(t)
        self.dirty.clear()

    def summary(self, params: TextureParams) -> dict[str, float | str]:
        out: dict[str, float | str] = {}
        for slot, family in params.families.items():
            out[f"texture/{slot}/family"] = family
            out[f"texture/{slot}/hue"] = params.hues[slot]
        return out
