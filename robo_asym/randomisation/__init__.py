"""Domain randomisation: data-defined splits, per-episode samples, exact restore.

One :class:`RandomisationGroup` per concern (texture, colour, lighting, camera, dynamics, noise), each in
its own module under ``groups/`` and listed once in :mod:`~robo_asym.randomisation.registry`;
:class:`DomainModder` composes them for one model.
"""

from robo_asym.randomisation.group import Binding, RandomisationGroup
from robo_asym.randomisation.groups.texture import TEXTURE_SLOTS
from robo_asym.randomisation.modder import DomainModder, DomainSample, ImageNoise
from robo_asym.randomisation.params import Choices, Hues, IntRange, Names, Number, PhotoFolder, Photos, Range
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
    shipped_splits,
    swap_groups,
    unregister_split,
)
from robo_asym.randomisation.textures import PHOTO_DIR, PROCEDURAL_FAMILIES, TEXTURE_FAMILIES, shipped_photos

__all__ = [
    "GROUPS",
    "PHOTO_DIR",
    "PROCEDURAL_FAMILIES",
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
    "Number",
    "PhotoFolder",
    "Photos",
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
    "shipped_photos",
    "shipped_splits",
    "swap_groups",
    "sweep_factors",
    "unregister_group",
    "unregister_split",
]
