"""Domain randomisation: data-defined splits, per-episode samples, exact restore.

One :class:`RandomisationGroup` per concern (texture, colour, lighting, camera, dynamics, noise), each in
its own module under ``groups/`` and listed once in :mod:`~robo_asym.randomisation.registry`;
:class:`DomainModder` composes them for one model.
"""

from robo_asym.randomisation.group import Binding, RandomisationGroup
from robo_asym.randomisation.groups.texture import TEXTURE_SLOTS
from robo_asym.randomisation.modder import DomainModder, DomainSample, ImageNoise
from robo_asym.randomisation.params import Choices, Hues, IntRange, Names, Range
from robo_asym.randomisation.registry import (
    GROUPS,
    get_group,
    register_group,
    registered_groups,
    sweep_factors,
    unregister_group,
)
from robo_asym.randomisation.splits import (
    SPLITS_FILE,
    Split,
    available_splits,
    differing_groups,
    get_split,
    load_splits,
    register_split,
    swap_groups,
)
from robo_asym.randomisation.textures import TEXTURE_FAMILIES

__all__ = [
    "GROUPS",
    "SPLITS_FILE",
    "TEXTURE_FAMILIES",
    "TEXTURE_SLOTS",
    "Binding",
    "Choices",
    "DomainModder",
    "DomainSample",
    "Hues",
    "ImageNoise",
    "IntRange",
    "Names",
    "RandomisationGroup",
    "Range",
    "Split",
    "available_splits",
    "differing_groups",
    "get_group",
    "get_split",
    "load_splits",
    "register_group",
    "register_split",
    "registered_groups",
    "swap_groups",
    "sweep_factors",
    "unregister_group",
]
