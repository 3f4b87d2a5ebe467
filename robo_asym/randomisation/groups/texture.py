"""Texture group: procedural or photographic textures for the scene's texture slots, blended with the
canonical pixels.

Edited ``tex_data`` reaches the image only once the texture is uploaded to the render context, so
``apply`` and ``restore`` upload every texture they write (through the env's renderer).

The ``photo`` family needs photographs: ``photos`` (names of the shipped ones) and/or ``photo_dir`` (a
folder of PNG/JPEG images); both are optional parameters, and both are read when the split is validated
(once per process), so a bad name, folder or file fails before any MuJoCo work.
"""

from __future__ import annotations

import colorsys
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import mujoco
import numpy as np

from robo_asym.randomisation.group import Binding, RandomisationGroup
from robo_asym.randomisation.params import Choices, Hues, Number, PhotoFolder, Photos, Range
from robo_asym.randomisation.textures import (
    PHOTO_FAMILY,
    TEXTURE_FAMILIES,
    load_photo_dir,
    load_shipped_photos,
    make_texture,
    sample_colour,
    shipped_photos,
)

#: How often the object slot is redrawn at most to meet a split's ``object_contrast``.
CONTRAST_TRIES = 10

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


def check_photo_sources(group: str, out: dict[str, Any], split: str) -> dict[str, Any]:
    """``out`` (a cleaned entry) if it names photos exactly when its families include ``photo``."""
    given = [k for k in ("photos", "photo_dir") if k in out]
    if PHOTO_FAMILY in out["families"] and not given:
        raise ValueError(
            f"split {split!r}, {group}.families: family {PHOTO_FAMILY!r} needs 'photos' (shipped: "
            f"{list(shipped_photos())}) or 'photo_dir' (a folder of PNG/JPEG images)")
    if given and PHOTO_FAMILY not in out["families"]:
        raise ValueError(f"split {split!r}, {group}.{given[0]}: given, but {PHOTO_FAMILY!r} is not among the "
                         f"families {out['families']}")
    return out


class TextureGroup(RandomisationGroup):
    """Strength blends each slot from the canonical pixels (0) to the full texture (>= 1).

    Each slot draws a family, two colours and the family's pixels, in slot order. With ``object_contrast``
    > 0 the object slot is then redrawn until its mean colour differs enough from the table's, so the block
    does not vanish against the table (the table and the other slots keep their draws).
    """

    name = "texture"
    sweep_factor = "texture"
    params = {
        "slots": Choices(tuple(TEXTURE_SLOTS), "texture slot"),
        "families": Choices(TEXTURE_FAMILIES, "texture family"),
        "hues": Hues(),
        "saturation": Range(unit=True),
        "value": Range(unit=True),
        "photos": Photos(),
        "photo_dir": PhotoFolder(),
        "object_contrast": Number(0.0, 1.0),
    }
    #: Parameters a split's entry may leave out (the ``photo`` family needs ``photos`` or ``photo_dir``;
    #: ``object_contrast`` defaults to 0, no constraint).
    optional: ClassVar[tuple[str, ...]] = ("photos", "photo_dir", "object_contrast")
    fields = ("tex_data",)

    @classmethod
    def validate(cls, entry: Any, split: str = "custom") -> dict[str, Any]:
        """As :meth:`RandomisationGroup.validate`; ``photos`` / ``photo_dir`` are given exactly when ``photo``
        is among the families."""
        return check_photo_sources(cls.name, super().validate(entry, split), split)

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
        mix = min(1.0, strength)
        out = TextureParams(pixels={}, families={}, hues={})
        photos = photo_bank(spec) if PHOTO_FAMILY in spec["families"] else ()
        for slot in spec["slots"]:
            self._draw_slot(spec, slot, mix, photos, rng, out)
        need = float(spec.get("object_contrast", 0.0))
        if need > 0 and "object" in out.families and "table" in out.families:
            self._separate_object(spec, mix, photos, rng, out, need)
        return out

    def _draw_slot(self, spec: Mapping[str, Any], slot: str, mix: float, photos: tuple[np.ndarray, ...],
                   rng: np.random.Generator, out: TextureParams) -> None:
        """Draw one slot's family, colours and pixels (in this order) into ``out``."""
        m, t = self.model, self.texture_ids[slot]
        h, w = int(m.tex_height[t]), int(m.tex_width[t])
        family = str(spec["families"][int(rng.integers(len(spec["families"])))])
        c1 = sample_colour(rng, spec["hues"], spec["saturation"], spec["value"])
        c2 = sample_colour(rng, spec["hues"], spec["saturation"], spec["value"])
        tex = make_texture(family, h, w, c1, c2, rng, photos)
        if mix < 1.0:
            canon = self.defaults["tex_data"][self.slices[t]].reshape(h, w, 3).astype(np.float64)
            tex = np.clip(np.rint((1 - mix) * canon + mix * tex), 0, 255).astype(np.uint8)
        out.pixels[t] = tex
        out.families[slot] = family
        out.hues[slot] = float(colorsys.rgb_to_hsv(*[float(x) for x in c1])[0])

    def _separate_object(self, spec: Mapping[str, Any], mix: float, photos: tuple[np.ndarray, ...],
                         rng: np.random.Generator, out: TextureParams, need: float) -> None:
        """Redraw the object slot (at most :data:`CONTRAST_TRIES` times, after every other draw) until its mean
        colour lies at least ``need`` (RGB distance, channels in [0, 1]) from the table's; keep the best draw."""
        obj, table = self.texture_ids["object"], self.texture_ids["table"]
        ref = out.pixels[table].reshape(-1, 3).mean(axis=0) / 255.0

        def distance() -> float:
            return float(np.linalg.norm(out.pixels[obj].reshape(-1, 3).mean(axis=0) / 255.0 - ref))

        best = (distance(), out.pixels[obj], out.families["object"], out.hues["object"])
        for _ in range(CONTRAST_TRIES):
            if best[0] >= need:
                break
            self._draw_slot(spec, "object", mix, photos, rng, out)
            if distance() > best[0]:
                best = (distance(), out.pixels[obj], out.families["object"], out.hues["object"])
        _, out.pixels[obj], out.families["object"], out.hues["object"] = best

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


def photo_bank(spec: Mapping[str, Any]) -> tuple[np.ndarray, ...]:
    """The photographs a validated texture entry names: its shipped ``photos``, then its ``photo_dir``'s images
    (both cached per process, so this costs a dictionary look-up per reset)."""
    shipped = load_shipped_photos(spec.get("photos", ()))
    return shipped + (load_photo_dir(spec["photo_dir"]) if "photo_dir" in spec else ())
