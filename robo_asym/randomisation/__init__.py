"""Domain randomisation: data-defined splits, per-episode samples, exact restore."""

from robo_asym.randomisation.modder import DomainModder, DomainSample, ImageNoise, apply_image_noise
from robo_asym.randomisation.splits import (
    GROUPS,
    SPLITS_FILE,
    TEXTURE_FAMILIES,
    TEXTURE_SLOTS,
    Split,
    available_splits,
    get_split,
    load_splits,
    register_split,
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
    "apply_image_noise",
    "available_splits",
    "get_split",
    "load_splits",
    "register_split",
]
