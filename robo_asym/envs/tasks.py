"""Task definitions: the gymnasium-robotics Fetch semantics, as data.

Values follow gymnasium-robotics 1.4.2 (FetchReach/Push/PickAndPlace-v4) so success rates compare
with published HER numbers: 5 cm success threshold, sparse reward -1/0, 50-step episodes,
4-D action (gripper displacement x 5 cm, finger command), 20 physics substeps of 2 ms.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from robo_asym import specs


@dataclass(frozen=True)
class PeekSpec:
    """The information-gathering layer of ``peek_push`` (a Heaven-Hell structure on the table).

    Two goal pads lie ``pad_offset`` either side (along y) of the goal the actor is given; a fair coin
    per episode says which one counts. A marker plate on the table (``marker_offset`` from the gripper's
    start, jittered by ``marker_jitter``) shows a flag on its +y or -y end, the side of the true pad, but
    only while the gripper is above it (xy within ``reveal_radius``, no higher than ``reveal_height``
    over the table top). Nothing else the actor sees depends on the side. Distances in metres.
    """

    pad_offset: float = 0.075
    marker_offset: tuple[float, float] = (0.0, 0.16)
    marker_jitter: float = 0.02
    reveal_radius: float = 0.035
    reveal_height: float = 0.12
    #: The block starts at least this far (xy) from the marker, so it never hides the flags.
    marker_clearance: float = 0.07


@dataclass(frozen=True)
class TaskSpec:
    """One Fetch task. Distances in metres."""

    name: str
    has_object: bool
    block_gripper: bool
    gripper_extra_height: float
    target_in_the_air: bool
    target_offset: tuple[float, float, float]
    obj_range: float
    target_range: float
    distance_threshold: float = 0.05
    n_substeps: int = 20
    max_episode_steps: int = 50
    initial_qpos: dict[str, tuple[float, ...]] = field(default_factory=dict)
    peek: PeekSpec | None = None

    @property
    def gripper_actuated(self) -> bool:
        return not self.block_gripper

    def obs_spec(self, image_size: int | None, percept: bool = False) -> specs.ObsSpec:
        """This task's observation spec; ``image_size=None`` for ``obs_mode="state"`` (and ``"percept"``,
        with ``percept=True``)."""
        return specs.obs_spec_for(self.has_object, image_size, peek=self.peek is not None, percept=percept)

    def obs_spec_for_mode(self, obs_mode: str, image_size: int) -> specs.ObsSpec:
        """The observation spec of this task's env in ``obs_mode`` (``image_size`` counts for pixels only)."""
        return self.obs_spec(image_size if obs_mode == "pixels" else None, percept=obs_mode == "percept")


_ROBOT_QPOS = {"robot0:slide0": (0.405,), "robot0:slide1": (0.48,), "robot0:slide2": (0.0,)}
_OBJECT_QPOS = {"object0:joint": (1.25, 0.53, 0.4, 1.0, 0.0, 0.0, 0.0)}

_PUSH = TaskSpec(
    name="push",
    has_object=True,
    block_gripper=True,
    gripper_extra_height=0.0,
    target_in_the_air=False,
    target_offset=(0.0, 0.0, 0.0),
    obj_range=0.15,
    target_range=0.15,
    initial_qpos={**_ROBOT_QPOS, **_OBJECT_QPOS},
)

TASKS: dict[str, TaskSpec] = {
    "reach": TaskSpec(
        name="reach",
        has_object=False,
        block_gripper=True,
        gripper_extra_height=0.2,
        target_in_the_air=True,
        target_offset=(0.0, 0.0, 0.0),
        obj_range=0.15,
        target_range=0.15,
        initial_qpos={**_ROBOT_QPOS, "robot0:slide0": (0.4049,)},
    ),
    "push": _PUSH,
    # push with two look-alike goal pads and a marker that tells which one counts (see PeekSpec). The
    # actor's goal is the midpoint of the pads, so target_range bounds the midpoint's x; its y range is
    # narrowed by pad_offset so that both pads stay where push's goals lie. 60 steps leave the detour time.
    "peek_push": dataclasses.replace(_PUSH, name="peek_push", max_episode_steps=60, peek=PeekSpec()),
    "pick_and_place": dataclasses.replace(_PUSH, name="pick_and_place", block_gripper=False,
                                          gripper_extra_height=0.2, target_in_the_air=True),
}


def get_task(name: str) -> TaskSpec:
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; valid: {sorted(TASKS)}")
    return TASKS[name]


def mat2euler(mat: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) -> static-frame xyz Euler angles (the convention of gymnasium-robotics'
    Fetch observation): R = Rz(c) Ry(b) Rx(a) -> (a, b, c)."""
    cy = np.hypot(mat[0, 0], mat[1, 0])
    if cy > 1e-9:
        return np.array([np.arctan2(mat[2, 1], mat[2, 2]), np.arctan2(-mat[2, 0], cy),
                         np.arctan2(mat[1, 0], mat[0, 0])])
    return np.array([np.arctan2(-mat[1, 2], mat[1, 1]), np.arctan2(-mat[2, 0], cy), 0.0])
