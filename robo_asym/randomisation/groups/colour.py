"""Colour group: blend named materials' ``mat_rgba`` towards a random colour.

``mat_rgba`` takes effect at the next render with no further call; ``geom_rgba`` would only colour
geoms without a material, so the group edits materials.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from robo_asym.randomisation.group import RandomisationGroup
from robo_asym.randomisation.params import Hues, Names, Range
from robo_asym.randomisation.textures import sample_colour


@dataclass
class ColourParams:
    rgba: dict[int, np.ndarray]  # material id -> (4,)
    amounts: dict[str, float]  # material name -> blend amount in [0, 1]


class ColourGroup(RandomisationGroup):
    """Each material's RGB moves ``amount * strength`` (at most 1) of the way to a colour drawn from the hues."""

    name = "colour"
    sweep_factor = "texture"
    params = {
        "materials": Names("material"),
        "hues": Hues(),
        "saturation": Range(unit=True),
        "value": Range(unit=True),
        "amount": Range(unit=True),
    }
    fields = ("mat_rgba",)

    def sample(self, spec: Mapping[str, Any], strength: float, rng: np.random.Generator) -> ColourParams:
        out = ColourParams(rgba={}, amounts={})
        for name in spec["materials"]:
            mid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_MATERIAL, name)
            if mid < 0:
                raise ValueError(f"colour group names unknown material {name!r}")
            amount = min(1.0, self.params["amount"].draw(rng, spec["amount"], strength))
            colour = sample_colour(rng, spec["hues"], spec["saturation"], spec["value"])
            rgba = self.defaults["mat_rgba"][mid].copy()
            rgba[:3] = (1 - amount) * rgba[:3] + amount * colour
            out.rgba[mid] = rgba
            out.amounts[name] = amount
        return out

    def apply(self, params: ColourParams) -> None:
        for mid, rgba in params.rgba.items():
            self.model.mat_rgba[mid] = rgba

    def summary(self, params: ColourParams) -> dict[str, float | str]:
        return {f"colour/{name}/amount": amount for name, amount in params.amounts.items()}
