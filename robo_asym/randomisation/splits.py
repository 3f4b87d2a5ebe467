"""Randomisation splits: named, data-defined parameter ranges (``assets/splits/splits.json``).

A split maps group -> parameter -> value. Numeric ranges are magnitudes ``[lo, hi]``: a value
``m ~ U(lo, hi) * strength`` is applied as a signed offset, a random-direction offset, a
random-axis rotation or a factor ``exp(+-m)``, as the group declares for that parameter
(:class:`~robo_asym.randomisation.params.Range`; one module per group under ``groups/``).
Users add their own splits with :func:`register_split` or :func:`load_splits`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robo_asym.randomisation.registry import GROUPS, get_group

SPLITS_FILE = Path(__file__).resolve().parents[2] / "assets" / "splits" / "splits.json"


@dataclass(frozen=True)
class Split:
    """A validated randomisation split. ``groups`` holds only the groups it randomises."""

    name: str
    groups: Mapping[str, Mapping[str, Any]]
    description: str = ""
    source: str = field(default="", compare=False)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "description": self.description, "groups": json.loads(json.dumps(self.groups))}


def validate_split(name: str, spec: Mapping[str, Any], source: str = "") -> Split:
    """Check a split's groups and parameters; raises ValueError naming the problem and valid choices.

    Each group's entry is checked against that group's declared parameters
    (:meth:`~robo_asym.randomisation.group.RandomisationGroup.validate`).
    """
    if not isinstance(spec, Mapping) or "groups" not in spec:
        raise ValueError(f"split {name!r}: expected a mapping with a 'groups' entry")
    groups: dict[str, dict[str, Any]] = {}
    for group, params in dict(spec["groups"]).items():
        if group not in GROUPS:
            raise ValueError(f"split {name!r}: unknown group {group!r}; valid groups: {list(GROUPS)}")
        groups[group] = get_group(group).validate(params, split=name)
    return Split(name=name, groups=groups, description=str(spec.get("description", "")), source=source)


_REGISTRY: dict[str, Split] = {}


def load_splits(path: str | Path) -> dict[str, Split]:
    """Read and validate every split in a JSON file and add them to the registry."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read splits file {path}: {exc}") from exc
    out = {name: validate_split(name, spec, str(path)) for name, spec in raw.items() if not name.startswith("_")}
    _REGISTRY.update(out)
    return out


def register_split(name: str, spec: Mapping[str, Any]) -> Split:
    """Add (or replace) a split from a dict of the same form as the JSON file's entries."""
    split = validate_split(name, spec, "register_split")
    _REGISTRY[name] = split
    return split


def available_splits() -> list[str]:
    if not _REGISTRY:
        load_splits(SPLITS_FILE)
    return sorted(_REGISTRY)


def get_split(split: str | Split | Mapping[str, Any]) -> Split:
    """A split by name, or a :class:`Split`, or a dict spec (validated)."""
    if isinstance(split, Split):
        return split
    if isinstance(split, Mapping):
        return validate_split(str(split.get("name", "custom")), split, "dict")
    names = available_splits()
    if split not in _REGISTRY:
        raise ValueError(f"unknown randomisation split {split!r}; valid: {names}")
    return _REGISTRY[split]


def differing_groups(base: str | Split, donor: str | Split) -> list[str]:
    """The groups (in :data:`GROUPS` order) that ``donor`` randomises differently from ``base``."""
    b, d = get_split(base), get_split(donor)
    return [g for g in GROUPS if b.groups.get(g) != d.groups.get(g)]


def swap_groups(base: str | Split, donor: str | Split, groups: list[str] | tuple[str, ...]) -> Split:
    """``base`` with the named groups taken from ``donor`` (a group ``donor`` leaves alone is dropped).

    The attribution question "which of heldout's changes breaks transfer?" is answered by
    evaluating ``swap_groups("train", "heldout", [g])`` for each of ``differing_groups``.
    """
    b, d = get_split(base), get_split(donor)
    bad = [g for g in groups if g not in GROUPS]
    if bad or not groups:
        raise ValueError(f"unknown randomisation group(s) {bad or list(groups)}; valid: {list(GROUPS)}")
    swapped = {g: p for g, p in b.groups.items() if g not in groups}
    swapped.update({g: d.groups[g] for g in groups if g in d.groups})
    name = f"{b.name}+{d.name}:{'+'.join(groups)}"
    return Split(name=name, groups={g: swapped[g] for g in GROUPS if g in swapped},
                 description=f"{b.name} with {', '.join(groups)} from {d.name}", source="swap_groups")
