"""The one table of randomisation groups, in stream order.

A group's position in the table picks its random stream (``DomainModder.sample`` spawns one child
seed per group, in this order), so a new group goes at the END: the existing groups then keep
drawing exactly the numbers they drew before for the same seed. Adding a group is a new module
under ``groups/``, one line in :data:`_BUILTIN`, and its entries in the splits file.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any, overload

from robo_asym.randomisation.group import RandomisationGroup
from robo_asym.randomisation.groups.camera import CameraGroup
from robo_asym.randomisation.groups.colour import ColourGroup
from robo_asym.randomisation.groups.distractors import DistractorsGroup
from robo_asym.randomisation.groups.dynamics import DynamicsGroup
from robo_asym.randomisation.groups.lighting import LightingGroup
from robo_asym.randomisation.groups.noise import NoiseGroup
from robo_asym.randomisation.groups.texture import TextureGroup

#: The sweep factor that scales every group at once (the global strength).
ALL_GROUPS_FACTOR = "strength"

_BUILTIN: tuple[type[RandomisationGroup], ...] = (
    TextureGroup,
    ColourGroup,
    LightingGroup,
    CameraGroup,
    DynamicsGroup,
    NoiseGroup,
    DistractorsGroup,
)
_TABLE: dict[str, type[RandomisationGroup]] = {g.name: g for g in _BUILTIN}


def registered_groups() -> tuple[type[RandomisationGroup], ...]:
    """The group classes, in stream order."""
    return tuple(_TABLE.values())


def get_group(name: str) -> type[RandomisationGroup]:
    if name not in _TABLE:
        raise ValueError(f"unknown randomisation group {name!r}; valid: {list(_TABLE)}")
    return _TABLE[name]


def register_group(group: type[RandomisationGroup]) -> type[RandomisationGroup]:
    """Append a group to the table (after every existing one, so their streams stay put); usable as a
    class decorator. Envs built afterwards bind it, and splits may then name it."""
    if not (isinstance(group, type) and issubclass(group, RandomisationGroup)):
        raise ValueError(f"expected a RandomisationGroup subclass, got {group!r}")
    name = getattr(group, "name", None)
    if not isinstance(name, str) or not name or name in _TABLE:
        raise ValueError(f"a group needs a new, non-empty name; {name!r} is taken or invalid (have {list(_TABLE)})")
    if getattr(group, "sweep_factor", None) == ALL_GROUPS_FACTOR:
        raise ValueError(f"sweep factor {ALL_GROUPS_FACTOR!r} is reserved for the global strength")
    _TABLE[name] = group
    return group


def unregister_group(name: str) -> None:
    """Remove a group added with :func:`register_group` (the built-in groups stay)."""
    if name in {g.name for g in _BUILTIN}:
        raise ValueError(f"{name!r} is a built-in randomisation group and cannot be removed")
    get_group(name)
    del _TABLE[name]


def sweep_factors() -> dict[str, tuple[str, ...]]:
    """Transfer-sweep factor -> the groups its level scales, in stream order; ``"strength"`` -> ``()``,
    meaning every group (the global strength)."""
    out: dict[str, tuple[str, ...]] = {}
    for g in _TABLE.values():
        if g.sweep_factor is not None:
            out[g.sweep_factor] = (*out.get(g.sweep_factor, ()), g.name)
    out[ALL_GROUPS_FACTOR] = ()
    return out


class GroupNames(Sequence[str]):
    """The registered groups' names in stream order: a read-only live view of the table, equal to the
    tuple of names (so code that imported it sees groups registered later)."""

    @overload
    def __getitem__(self, i: int) -> str: ...
    @overload
    def __getitem__(self, i: slice) -> tuple[str, ...]: ...
    def __getitem__(self, i: Any) -> Any:
        return tuple(_TABLE)[i]

    def __len__(self) -> int:
        return len(_TABLE)

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(_TABLE))

    def __contains__(self, name: object) -> bool:
        return name in _TABLE

    def __eq__(self, other: object) -> bool:
        if isinstance(other, (GroupNames, tuple)):
            return tuple(self) == tuple(other)
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]  # it changes when a group is registered

    def __repr__(self) -> str:
        return repr(tuple(_TABLE))


GROUPS = GroupNames()
