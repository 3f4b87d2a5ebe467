"""Domain randomisation: data-defined splits, per-episode samples, exact restore."""

from robo_asym.randomisation.modder import DomainModder, DomainSample, ImageNoise
from robo_asym.randomisation.splits import (
    GROUPS,
    SPLITS_FILE,
    TEXTURE_FAMILIES,
    TEXTURE_SLOTS,
    Split,
    available_splits,
    differing_groups,
    get_split,
    load_splits,
    register_split,
    swap_groups,
)

__all__ = [
    "GROUPS",
    "SPLITS_FILE",
    "TEXTURE_FAMILIES",
    "TEXTURE_SLOTS",
    "DomainModder",
    "DomainSample",
    "ImageNoise",
    "Split",
    "available_splits",
    "differing_groups",
    "get_split",
    "load_splits",
    "register_split",
    "swap_groups",
]
