"""Distractors group: 0 to 3 random primitives (box, cylinder, sphere) as clutter on the table.

Model side. MuJoCo cannot add bodies to a compiled model, so the scene pre-allocates slots
(``distractor{k}``: a free body with one geom, its own material and 32x32 texture; see
``assets/scenes/distractor_slot.xml``). A *parked* slot (the canonical state) is hidden (geom group 3,
which the renderer does not draw), collides with nothing (``contype = conaffinity = 0``, also on the
body, which is what the collision broad phase reads) and is gravity-compensated, so it floats still
inside the table. :meth:`DistractorsGroup.apply` turns a slot into the drawn shape: ``geom_type`` and
``geom_size``, with ``geom_rbound`` / ``geom_aabb`` (the collision filters read them; the slot has no
bounding-volume tree because it was compiled non-colliding, so only these need updating), the
shape's mass and diagonal inertia at :data:`DENSITY`, gravity back on, collisions on (``condim`` 6 for
spheres, so rolling friction stops them, 3 otherwise) and its texture pixels (uploaded to the render
context). Then ``mj_setConst`` recomputes what MuJoCo derives from masses (``body_invweight0``, the
gravity-compensation count, ...). Resting clutter would cost more physics than the rest of the scene
(a cylinder on the table is ~5 contacts through the general convex collider), so in an episode with
distractors MuJoCo's sleeping is enabled for the distractor trees only (``tree_sleep_policy``: the
robot and the block never sleep): a distractor nothing touches sleeps, and a contact with an awake body
wakes it. :meth:`~DistractorsGroup.restore` parks every slot again, exactly
(the canonical texture pixels are written back but not uploaded: a parked slot is not drawn).

Sampling vs placement. :meth:`~DistractorsGroup.sample` draws, from the group's own stream, the count
(``count`` ``[lo, hi]`` whole numbers, scaled by ``min(1, strength)`` and rounded), the clearance, and
for each used slot (from that slot's own child stream, so the count does not shift the other
slots' draws): the shape (from ``shapes``), half-extents ``U(size)`` (box: three; cylinder: radius and
half-height; sphere: radius), a yaw, a texture family (from ``families``) with two colours
(``hues``, ``saturation``, ``value``), and :data:`CANDIDATES` candidate table positions. Sizes and
colours are not scaled by strength. The env places the slots once it has drawn the episode's layout
(:meth:`~DistractorsGroup.place`): each used slot, in order, takes its first candidate whose footprint
(the radius of its bounding circle in xy, ``r``) keeps at least ``clearance`` from

- the table's edge: the candidate lies :data:`EDGE_MARGIN` + ``r`` inside the table top (by construction);
- keep-out capsules (a segment and a radius; see :func:`keepouts`): with an object, the block-goal
  corridor (from :data:`APPROACH` behind the block's start, where a pusher stands, to the goal) and the
  gripper's path from its start to the block, both :data:`GRIPPER_RADIUS` wide; for reach (no block),
  the gripper's path from its start to the goal. These contain the block's start footprint, the goal
  (xy) and the gripper's start, so a distractor never overlaps the block or the goal;
- every slot placed before it (``r_i + r_j + clearance``).

A slot with no valid candidate is parked again (``info["domain"]["distractors/placed"]`` counts the
slots placed). Distractors rest on the table top, upright, at the drawn yaw.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from robo_asym.randomisation.group import Binding, RandomisationGroup
from robo_asym.randomisation.groups.texture import check_photo_sources, photo_bank
from robo_asym.randomisation.params import Choices, Hues, IntRange, Number, Photos, Range
from robo_asym.randomisation.textures import PHOTO_FAMILY, TEXTURE_FAMILIES, make_texture, sample_colour

#: The shapes a slot can take.
SHAPES: tuple[str, ...] = ("box", "cylinder", "sphere")
_GEOM_TYPES = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
               "sphere": mujoco.mjtGeom.mjGEOM_SPHERE}
#: The most distractors a split may ask for (the slots the scene pre-allocates).
MAX_COUNT = 3
#: Distractor density, kg/m^3 (plastic or wood clutter; the 5 cm block weighs 2 kg).
DENSITY = 1000.0
#: Candidate table positions drawn per slot.
CANDIDATES = 32
#: Keep this far (m) inside the table's edge, on top of the footprint radius.
EDGE_MARGIN = 0.02
#: Half-width (m) of the keep-out capsules: the gripper's fingers and palm seen from above.
GRIPPER_RADIUS = 0.05
#: How far (m) behind the block's start, away from the goal, the block-goal corridor begins.
APPROACH = 0.08
_VISIBLE_GROUP = 0
_SLOT_NAME = "distractor{}"


@dataclass(frozen=True)
class SlotCount(IntRange):
    """``[lo, hi]`` whole numbers in ``minimum..maximum``."""

    maximum: int = MAX_COUNT

    def validate(self, value: Any, where: str) -> list[int]:
        lo, hi = super().validate(value, where)
        if hi > self.maximum:
            raise ValueError(f"{where}: need whole numbers in {self.minimum}..{self.maximum}, got {value!r}")
        return [lo, hi]


@dataclass(frozen=True)
class HalfSize(Range):
    """``[lo, hi]`` half-extents in metres, ``minimum <= lo <= hi <= maximum``."""

    minimum: float = 0.005
    maximum: float = 0.1

    def validate(self, value: Any, where: str) -> list[float]:
        lo, hi = super().validate(value, where)
        if lo < self.minimum or hi > self.maximum:
            raise ValueError(f"{where}: half-extents must lie in [{self.minimum}, {self.maximum}] m, got {value!r}")
        return [lo, hi]


@dataclass
class SlotDraw:
    """One used slot's draw."""

    shape: str
    size: np.ndarray  # (3,) MuJoCo geom_size: box (sx, sy, sz); cylinder (r, h, 0); sphere (r, 0, 0)
    yaw: float  # rad, about the world z axis
    family: str  # texture family
    pixels: np.ndarray  # (h, w, 3) uint8 texture
    candidates: np.ndarray  # (CANDIDATES, 2) table positions (world xy), first valid one wins

    @property
    def half(self) -> np.ndarray:
        """Half-extents of the axis-aligned bounding box in the body frame, (3,)."""
        s = self.size
        return {"box": s.copy(), "cylinder": np.array([s[0], s[0], s[1]]), "sphere": np.full(3, s[0])}[self.shape]

    @property
    def footprint(self) -> float:
        """Radius of the bounding circle in xy (any yaw)."""
        return float(np.hypot(*self.size[:2])) if self.shape == "box" else float(self.size[0])


@dataclass
class DistractorParams:
    count: int  # slots used this episode (the first ``count``)
    clearance: float  # m
    slots: list[SlotDraw]  # the used slots' draws, in slot order
    positions: list[np.ndarray | None] = field(default_factory=list)  # per used slot, set by ``place``


def keepouts(
    gripper_xy: np.ndarray, goal_xy: np.ndarray, block_xy: np.ndarray | None
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The keep-out capsules ``(start, end, radius)`` of an episode's layout (world xy)."""
    gripper_xy, goal_xy = np.asarray(gripper_xy, float)[:2], np.asarray(goal_xy, float)[:2]
    if block_xy is None:
        return [(gripper_xy, goal_xy, GRIPPER_RADIUS)]
    block_xy = np.asarray(block_xy, float)[:2]
    line = goal_xy - block_xy
    length = float(np.linalg.norm(line))
    behind = block_xy - (line / length) * APPROACH if length > 1e-9 else block_xy
    return [(behind, goal_xy, GRIPPER_RADIUS), (gripper_xy, block_xy, GRIPPER_RADIUS)]


def segment_distance(points: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Distance of each of ``points`` (N, 2) to the segment ``start``-``end``, (N,)."""
    d = end - start
    denom = float(d @ d)
    t = np.zeros(len(points)) if denom < 1e-18 else np.clip((points - start) @ d / denom, 0.0, 1.0)
    return np.linalg.norm(points - (start + t[:, None] * d), axis=1)


def choose_positions(
    footprints: Sequence[float],
    candidates: Sequence[np.ndarray],
    capsules: Sequence[tuple[np.ndarray, np.ndarray, float]],
    clearance: float,
) -> list[np.ndarray | None]:
    """Per slot, in order, its first candidate clear of every capsule and of the slots placed before it
    (None where no candidate is)."""
    placed: list[tuple[np.ndarray, float]] = []
    out: list[np.ndarray | None] = []
    for r, cands in zip(footprints, candidates):
        ok = np.ones(len(cands), dtype=bool)
        for start, end, radius in capsules:
            ok &= segment_distance(cands, start, end) >= r + radius + clearance
        for pos, r_other in placed:
            ok &= np.linalg.norm(cands - pos, axis=1) >= r + r_other + clearance
        hits = np.flatnonzero(ok)
        pos = cands[hits[0]].copy() if len(hits) else None
        if pos is not None:
            placed.append((pos, r))
        out.append(pos)
    return out


def shape_inertia(shape: str, size: np.ndarray, density: float = DENSITY) -> tuple[float, np.ndarray]:
    """Mass (kg) and principal inertia (3,) of a solid primitive with MuJoCo's ``geom_size``."""
    if shape == "box":
        mass = 8.0 * size[0] * size[1] * size[2] * density
        sq = size**2
        return mass, mass / 3.0 * np.array([sq[1] + sq[2], sq[0] + sq[2], sq[0] + sq[1]])
    if shape == "cylinder":
        r, h = size[0], size[1]
        mass = math.pi * r * r * 2.0 * h * density
        side = mass * (3.0 * r * r + 4.0 * h * h) / 12.0
        return mass, np.array([side, side, mass * r * r / 2.0])
    r = size[0]
    mass = 4.0 / 3.0 * math.pi * r**3 * density
    return mass, np.full(3, 0.4 * mass * r * r)


class DistractorsGroup(RandomisationGroup):
    """Clutter on the table: see the module docstring for the model edits and the placement rule."""

    name = "distractors"
    sweep_factor = "distractors"
    params = {
        "count": SlotCount(minimum=0),
        "shapes": Choices(SHAPES, "distractor shape"),
        "size": HalfSize(),
        "families": Choices(TEXTURE_FAMILIES, "texture family"),
        "hues": Hues(),
        "saturation": Range(unit=True),
        "value": Range(unit=True),
        "clearance": Number(0.0, 0.2),
        "photos": Photos(),
    }
    #: ``photos`` (shipped photograph names) only with the ``photo`` family.
    optional = ("photos",)
    fields = (
        "geom_type", "geom_size", "geom_rbound", "geom_aabb", "geom_contype", "geom_conaffinity", "geom_group",
        "geom_condim", "body_contype", "body_conaffinity", "body_mass", "body_inertia", "body_gravcomp", "tex_data",
        "tree_sleep_policy",
    )

    def __init__(self, model: mujoco.MjModel, binding: Binding) -> None:
        super().__init__(model, binding)
        self.uploader = binding.uploader
        self.slots = self._find_slots(model)
        if self.slots:
            table = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table0")
            if table < 0:
                raise ValueError("the distractors group needs the table geom 'table0'")
            centre = model.body_pos[model.geom_bodyid[table]] + model.geom_pos[table]
            self.table_xy, self.table_half = centre[:2].copy(), model.geom_size[table][:2].copy()
            self.table_top = float(centre[2] + model.geom_size[table][2])
        self.dirty: set[int] = set()
        self._scratch: mujoco.MjData | None = None
        self._enableflags = int(model.opt.enableflags)  # restore writes it back (not an array field)

    @staticmethod
    def _find_slots(model: mujoco.MjModel) -> list[dict[str, Any]]:
        """Each slot's ids and addresses, in index order (slot k is body/geom/joint ``distractor{k}``)."""
        slots = []
        for k in range(MAX_COUNT):
            name = _SLOT_NAME.format(k)
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            if body < 0:
                break
            joint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{name}:joint")
            tex = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXTURE, f"tex_{name}")
            start = int(model.tex_adr[tex])
            slots.append({
                "body": body, "geom": mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name), "texture": tex,
                "qpos": int(model.jnt_qposadr[joint]), "qvel": int(model.jnt_dofadr[joint]),
                "tex_shape": (int(model.tex_height[tex]), int(model.tex_width[tex]), 3),
                "tex_slice": slice(start, start + int(model.tex_height[tex] * model.tex_width[tex] * 3)),
            })
        return slots

    # ------------------------------------------------------------------ per episode
    def sample(self, spec: Mapping[str, Any], strength: float, rng: np.random.Generator) -> DistractorParams:
        lo, hi = spec["count"]
        count = int(rng.integers(lo, hi + 1))  # drawn in this order: count, clearance, per-slot seeds
        count = int(math.floor(count * min(1.0, strength) + 0.5))
        seeds = rng.integers(0, 2**63 - 1, size=MAX_COUNT)
        if count > len(self.slots):
            raise ValueError(f"the split asks for {count} distractors but the model has {len(self.slots)} slots")
        # Only the used slots are drawn: each slot's stream is its own, so the others would not change.
        photos = photo_bank(spec) if PHOTO_FAMILY in spec["families"] else ()
        slots = [self._draw_slot(spec, np.random.default_rng(int(seeds[k])), self.slots[k], photos)
                 for k in range(count)]
        return DistractorParams(count=count, clearance=float(spec["clearance"]), slots=slots)

    @classmethod
    def validate(cls, entry: Any, split: str = "custom") -> dict[str, Any]:
        """As every group's; ``photos`` is given exactly when ``photo`` is among the families."""
        return check_photo_sources(cls.name, super().validate(entry, split), split)

    def _draw_slot(self, spec: Mapping[str, Any], rng: np.random.Generator, slot: Mapping[str, Any],
                   photos: tuple[np.ndarray, ...] = ()) -> SlotDraw:
        shape = str(spec["shapes"][int(rng.integers(len(spec["shapes"])))])
        dims = rng.uniform(spec["size"][0], spec["size"][1], size=3)
        size = {"box": dims, "cylinder": np.array([dims[0], dims[1], 0.0]), "sphere": np.array([dims[0], 0, 0])}
        yaw = float(rng.uniform(0.0, 2.0 * math.pi))
        family = str(spec["families"][int(rng.integers(len(spec["families"])))])
        c1 = sample_colour(rng, spec["hues"], spec["saturation"], spec["value"])
        c2 = sample_colour(rng, spec["hues"], spec["saturation"], spec["value"])
        h, w, _ = slot["tex_shape"]
        pixels = make_texture(family, h, w, c1, c2, rng, photos)
        draw = SlotDraw(shape=shape, size=size[shape], yaw=yaw, family=family, pixels=pixels,
                        candidates=np.zeros((0, 2)))
        margin = np.maximum(self.table_half - draw.footprint - EDGE_MARGIN, 0.0)
        draw.candidates = self.table_xy + rng.uniform(-margin, margin, size=(CANDIDATES, 2))
        return draw

    def apply(self, params: DistractorParams) -> None:
        if not params.count:
            return
        for k in range(params.count):
            self._activate(k, params.slots[k])
        m = self.model
        m.tree_sleep_policy[:] = mujoco.mjtSleepPolicy.mjSLEEP_NEVER
        trees = [int(m.body_treeid[self.slots[k]["body"]]) for k in range(params.count)]
        m.tree_sleep_policy[trees] = mujoco.mjtSleepPolicy.mjSLEEP_ALLOWED
        m.opt.enableflags = self._enableflags | int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        self._set_const()

    def _activate(self, k: int, draw: SlotDraw) -> None:
        m, slot = self.model, self.slots[k]
        g, b, half = slot["geom"], slot["body"], draw.half
        m.geom_type[g] = _GEOM_TYPES[draw.shape]
        m.geom_size[g] = draw.size
        m.geom_aabb[g] = [0.0, 0.0, 0.0, *half]
        m.geom_rbound[g] = float(np.linalg.norm(half)) if draw.shape != "sphere" else float(draw.size[0])
        m.geom_condim[g] = 6 if draw.shape == "sphere" else 3
        m.geom_contype[g] = m.geom_conaffinity[g] = m.body_contype[b] = m.body_conaffinity[b] = 1
        m.geom_group[g] = _VISIBLE_GROUP
        m.body_mass[b], m.body_inertia[b] = shape_inertia(draw.shape, draw.size)
        m.body_gravcomp[b] = 0.0
        m.tex_data[slot["tex_slice"]] = draw.pixels.reshape(-1)
        if self.uploader is not None:
            self.uploader.upload_texture(slot["texture"])
        self.dirty.add(k)

    def _park(self, k: int) -> None:
        """Write slot ``k``'s canonical (parked) values back."""
        slot, m, d = self.slots[k], self.model, self.defaults
        for name in self.fields:
            if name.startswith("geom_"):
                getattr(m, name)[slot["geom"]] = d[name][slot["geom"]]
            elif name.startswith("body_"):
                getattr(m, name)[slot["body"]] = d[name][slot["body"]]
        # Not uploaded: a parked slot is not drawn, and _activate uploads before it is drawn again.
        m.tex_data[slot["tex_slice"]] = d["tex_data"][slot["tex_slice"]]

    def restore(self) -> None:
        if not self.dirty:
            return
        for k in sorted(self.dirty):
            self._park(k)
        self.dirty.clear()
        self.model.tree_sleep_policy[:] = self.defaults["tree_sleep_policy"]
        self.model.opt.enableflags = self._enableflags
        self._set_const()

    def _set_const(self) -> None:
        if self._scratch is None:
            self._scratch = mujoco.MjData(self.model)
        mujoco.mj_setConst(self.model, self._scratch)

    def place(
        self,
        params: DistractorParams,
        data: mujoco.MjData,
        *,
        gripper_xy: np.ndarray,
        goal_xy: np.ndarray,
        block_xy: np.ndarray | None,
        extra_keepouts: Sequence[tuple[np.ndarray, np.ndarray, float]] = (),
    ) -> int:
        """Put the used slots on the table (``data.qpos``, zero velocity) by the module's rule; park the
        slots that find no place. ``extra_keepouts`` are more ``(start, end, radius)`` capsules to keep clear
        (peek_push's second pad and its marker). Call after ``apply``, before ``mj_forward``. Returns the
        slots placed."""
        used = params.slots[: params.count]
        params.positions = choose_positions(
            [s.footprint for s in used], [s.candidates for s in used],
            [*keepouts(gripper_xy, goal_xy, block_xy), *extra_keepouts], params.clearance,
        )
        unplaced = False
        for k, (draw, pos) in enumerate(zip(used, params.positions)):
            slot = self.slots[k]
            if pos is None:
                self._park(k)
                self.dirty.discard(k)
                unplaced = True
                continue
            quat = np.array([math.cos(draw.yaw / 2), 0.0, 0.0, math.sin(draw.yaw / 2)])
            data.qpos[slot["qpos"] : slot["qpos"] + 7] = [*pos, self.table_top + draw.half[2], *quat]
            data.qvel[slot["qvel"] : slot["qvel"] + 6] = 0.0
        if unplaced:
            self._set_const()
        return sum(p is not None for p in params.positions)

    def summary(self, params: DistractorParams) -> dict[str, float | str]:
        out: dict[str, float | str] = {"distractors/count": float(params.count)}
        for k in range(len(self.slots)):
            used = k < params.count
            out[f"distractors/{k}/shape"] = params.slots[k].shape if used else "none"
            out[f"distractors/{k}/size"] = float(params.slots[k].half.max()) if used else 0.0
        return out
