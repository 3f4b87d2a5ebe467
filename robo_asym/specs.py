"""Observation keys, shapes and the actor/critic split: the one place that names them.

The environment returns a ``dict`` observation with the keys below. Which keys the actor
may see is decided here and nowhere else: :data:`DEPLOYABLE_ACTOR_KEYS` are what a real robot has
(camera, joint encoders, the commanded goal); :data:`ACTOR_KEYS` adds ``percept``, a perfect
perception module's reading that only simulation has, for actors that are never exported;
:data:`PRIVILEGED_KEYS` exist only in the simulator and are for the critic and for losses, never
for the actor's input.

``achieved_goal`` is privileged: for push and pick it *is* the object position, on peek_push the object
position minus the hidden pad's offset (:func:`block_position` gives the object position on every task).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

IMAGE = "image"
PROPRIO = "proprio"
DESIRED_GOAL = "desired_goal"
ACHIEVED_GOAL = "achieved_goal"
STATE = "state"
PERCEPT = "percept"

#: What a real robot has, so what an exported policy and every image actor may receive.
DEPLOYABLE_ACTOR_KEYS: tuple[str, ...] = (IMAGE, PROPRIO, DESIRED_GOAL)
#: What any actor may receive: the above plus ``percept`` (``obs_mode="percept"`` only), what a perfect detector of
#: the block and the marker would give (:data:`PERCEPT_LAYOUT`): exact positions even where the gripper hides
#: the block, but nothing the scene does not show (never peek_push's side before the reveal). Only the
#: ``recurrent-percept`` actor reads it, and it cannot be exported.
ACTOR_KEYS: tuple[str, ...] = (*DEPLOYABLE_ACTOR_KEYS, PERCEPT)
#: Simulator-only quantities: critic inputs and auxiliary-loss targets.
PRIVILEGED_KEYS: tuple[str, ...] = (STATE, ACHIEVED_GOAL)
ALL_KEYS: tuple[str, ...] = (IMAGE, PROPRIO, DESIRED_GOAL, ACHIEVED_GOAL, STATE, PERCEPT)

#: What the actor's camera measures (EnvConfig.image_kind): ``rgb`` colour, or ``depth`` (an RGB-D sensor's
#: depth map, as a Fetch's head camera gives), encoded into the same uint8 (H, W, 3) image by :func:`encode_depth`
#: so that every network, augmentation, replay and export handles both alike.
IMAGE_KINDS: tuple[str, ...] = ("rgb", "depth")
#: Depth readings beyond this many metres (and zero, negative or non-finite ones) count as missing, as on a real
#: depth sensor: they become a hole (all three channels 0).
DEPTH_MAX_M = 3.0
#: Per camera, the (near, far) metres of the fine depth channel: the workspace as that camera sees it (the table,
#: the block and the gripper), at 0.8 m / 255 = 3.1 mm per level.
DEPTH_WINDOWS: dict[str, tuple[float, float]] = {
    "front": (0.45, 1.25),
    "side": (0.55, 1.35),
    "wrist": (0.02, 0.82),
}
#: The coarse depth channel's (near, far) metres: the whole view, 11.7 mm per level.
DEPTH_COARSE_M: tuple[float, float] = (0.02, DEPTH_MAX_M)


def depth_window(camera: str) -> tuple[float, float]:
    """The fine depth channel's (near, far) metres for ``camera``, or ValueError naming the valid cameras."""
    if camera not in DEPTH_WINDOWS:
        raise ValueError(f"no depth window for camera {camera!r}; valid: {sorted(DEPTH_WINDOWS)}")
    return DEPTH_WINDOWS[camera]


def depth_encoding(camera: str) -> dict[str, Any]:
    """The encoding of ``camera``'s depth images as plain JSON: an exported depth policy records it and
    encodes a robot's depth maps with it (:func:`encode_depth`), whatever this version's defaults become."""
    return {"window": list(depth_window(camera)), "coarse": list(DEPTH_COARSE_M), "max_m": DEPTH_MAX_M}


def encode_depth(depth_m: np.ndarray, window: tuple[float, float], coarse: tuple[float, float] = DEPTH_COARSE_M,
                 max_m: float = DEPTH_MAX_M) -> np.ndarray:
    """A depth map in metres (H, W) -> the uint8 (H, W, 3) image a depth actor reads.

    - channel 0: depth in the fine ``window`` (near, far), linear, clipped: 0 at near, 255 at far;
    - channel 1: depth over ``coarse`` (:data:`DEPTH_COARSE_M`), linear, clipped;
    - channel 2: 255 where the sensor measured a depth, 0 at a hole (missing, non-finite, <= 0 or beyond
      ``max_m``, :data:`DEPTH_MAX_M`), where channels 0 and 1 are 0 too.

    ``depth_m`` must be floating-point metres: an integer map (a uint16 millimetre image, as many drivers
    give) is refused rather than read as metres.

    The simulator and a real robot's loop (``robo_asym.Policy.act`` with a depth map) both encode through this
    one function, so the policy reads the same numbers in both."""
    d = np.asarray(depth_m)
    if not np.issubdtype(d.dtype, np.floating):
        raise ValueError(f"a depth map must be floating-point metres, got dtype {d.dtype} (a uint16 millimetre "
                         "image: divide by 1000.0)")
    d = d.astype(np.float32, copy=False)
    if d.ndim != 2:
        raise ValueError(f"a depth map must be (H, W) metres, got shape {d.shape}")
    for name, (lo, hi) in (("window", window), ("coarse", coarse)):
        if not 0.0 <= float(lo) < float(hi):
            raise ValueError(f"a depth {name} needs 0 <= near < far metres, got {(lo, hi)!r}")
    valid = np.isfinite(d) & (d > 0.0) & (d <= float(max_m))
    d = np.where(valid, d, 0.0)
    out = np.empty((*d.shape, 3), dtype=np.uint8)
    for c, (lo, hi) in enumerate(((float(window[0]), float(window[1])), (float(coarse[0]), float(coarse[1])))):
        out[..., c] = np.rint(np.clip((d - lo) / (hi - lo), 0.0, 1.0) * 255.0)
    out[..., 2] = 255
    out[~valid] = 0
    return out


GOAL_DIM = 3
ACTION_DIM = 4

#: Layout of ``proprio`` (what a real Fetch's encoders give), name -> (start, stop).
PROPRIO_LAYOUT: dict[str, tuple[int, int]] = {
    "grip_pos": (0, 3),
    "grip_velp": (3, 6),  # gripper linear velocity times control dt
    "finger_pos": (6, 8),
    "finger_vel": (8, 10),  # finger velocities times control dt
}
PROPRIO_DIM = 10

#: Layout of ``state`` for tasks with an object (gymnasium-robotics' 25-D Fetch observation order).
OBJECT_STATE_LAYOUT: dict[str, tuple[int, int]] = {
    "grip_pos": (0, 3),
    "object_pos": (3, 6),
    "object_rel_pos": (6, 9),
    "finger_pos": (9, 11),
    "object_rot": (11, 14),  # xyz Euler angles
    "object_velp": (14, 17),  # relative to the gripper, times dt
    "object_velr": (17, 20),
    "grip_velp": (20, 23),
    "finger_vel": (23, 25),
}
#: Layout of ``state`` for peek_push: push's, then which pad counts (+1: the pad at +y of the goal the
#: actor is given, -1: the one at -y) and where the marker is.
PEEK_STATE_LAYOUT: dict[str, tuple[int, int]] = {
    **OBJECT_STATE_LAYOUT,
    "peek_side": (25, 26),
    "marker_xy": (26, 28),
}
#: Layout of ``state`` for reach (no object).
REACH_STATE_LAYOUT: dict[str, tuple[int, int]] = {
    "grip_pos": (0, 3),
    "finger_pos": (3, 5),
    "grip_velp": (5, 8),
    "finger_vel": (8, 10),
}


#: Layout of ``percept`` (``obs_mode="percept"``): what the camera shows of the scene besides the robot, as
#: numbers, for tasks with an object.  On peek_push also the marker (visible) and its flag: the true pad's
#: side (+1 / -1) while the gripper is above the marker (when the image shows the flag), 0 otherwise.
PERCEPT_LAYOUT: dict[str, tuple[int, int]] = {"object_pos": (0, 3)}
PEEK_PERCEPT_LAYOUT: dict[str, tuple[int, int]] = {**PERCEPT_LAYOUT, "marker_xy": (3, 5), "peek_flag": (5, 6)}


def percept_layout(has_object: bool, peek: bool = False) -> dict[str, tuple[int, int]]:
    """The ``percept`` layout of a task (``ValueError`` for reach: nothing but the robot to perceive)."""
    if not has_object:
        raise ValueError("obs_mode='percept' needs a task with an object (push, pick_and_place, peek_push); "
                         "reach's actor has everything in proprio")
    return PEEK_PERCEPT_LAYOUT if peek else PERCEPT_LAYOUT


def state_layout(has_object: bool, peek: bool = False) -> dict[str, tuple[int, int]]:
    """The ``state`` layout of a task: PEEK_STATE_LAYOUT, OBJECT_STATE_LAYOUT or REACH_STATE_LAYOUT."""
    if peek and not has_object:
        raise ValueError("a peek task needs an object")
    return PEEK_STATE_LAYOUT if peek else OBJECT_STATE_LAYOUT if has_object else REACH_STATE_LAYOUT


def state_dim(has_object: bool, peek: bool = False) -> int:
    """Length of ``state``: 28 for peek_push, 25 with an object, 10 without (see :func:`state_layout`)."""
    return max(stop for _, stop in state_layout(has_object, peek).values())


def block_position(achieved_goal: Any, state: Any) -> Any:
    """The auxiliary loss's target (numpy or torch, ``(..., 3)``): what the camera shows the actor's image
    features should place, the block (``state``'s ``object_pos``) on tasks with an object and the gripper
    (``achieved_goal``) on reach. Not ``achieved_goal`` on every task: on peek_push that is the block minus
    the true pad's offset, which the image does not show before the reveal (a target only, never an input)."""
    if state.shape[-1] == state_dim(False):
        return achieved_goal
    a, b = OBJECT_STATE_LAYOUT["object_pos"]
    return state[..., a:b]


def obs_spec_for(has_object: bool, image_size: int | None, *, peek: bool = False, percept: bool = False) -> ObsSpec:
    """The observation spec of a Fetch task; ``image_size=None`` for ``obs_mode="state"`` and ``"percept"``
    (``percept=True``: with the ``percept`` key)."""
    return ObsSpec(
        image_shape=(image_size, image_size, 3) if image_size else None,
        proprio_dim=PROPRIO_DIM,
        state_dim=state_dim(has_object, peek),
        percept_dim=max(stop for _, stop in percept_layout(has_object, peek).values()) if percept else 0,
    )


@dataclass(frozen=True)
class ObsSpec:
    """Shapes of one environment's observation.

    ``image_shape`` is ``None`` in ``obs_mode="state"`` and ``"percept"``; ``percept_dim`` is 0 (no
    ``percept`` key) except in ``obs_mode="percept"``.
    """

    image_shape: tuple[int, int, int] | None
    proprio_dim: int
    state_dim: int
    goal_dim: int = GOAL_DIM
    action_dim: int = ACTION_DIM
    percept_dim: int = 0

    def shapes(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """Key -> (shape, dtype) for every key present."""
        out: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
        if self.image_shape is not None:
            out[IMAGE] = (self.image_shape, np.dtype(np.uint8))
        out[PROPRIO] = ((self.proprio_dim,), np.dtype(np.float32))
        out[DESIRED_GOAL] = ((self.goal_dim,), np.dtype(np.float32))
        out[ACHIEVED_GOAL] = ((self.goal_dim,), np.dtype(np.float32))
        out[STATE] = ((self.state_dim,), np.dtype(np.float32))
        if self.percept_dim:
            out[PERCEPT] = ((self.percept_dim,), np.dtype(np.float32))
        return out

    def to_dict(self) -> dict:
        return {
            "image_shape": list(self.image_shape) if self.image_shape else None,
            "proprio_dim": self.proprio_dim,
            "state_dim": self.state_dim,
            "goal_dim": self.goal_dim,
            "action_dim": self.action_dim,
            **({"percept_dim": self.percept_dim} if self.percept_dim else {}),
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> ObsSpec:
        shape = d.get("image_shape")
        return cls(
            image_shape=tuple(shape) if shape else None,
            proprio_dim=int(d["proprio_dim"]),
            state_dim=int(d["state_dim"]),
            goal_dim=int(d.get("goal_dim", GOAL_DIM)),
            action_dim=int(d.get("action_dim", ACTION_DIM)),
            percept_dim=int(d.get("percept_dim", 0)),
        )


class ActorObs(NamedTuple):
    """Everything the actor may see, and nothing else. Arrays share the leading batch/time shape.

    Build it with :func:`actor_view`; there is deliberately no field for ``state`` or
    ``achieved_goal``.
    """

    image: np.ndarray | None  # uint8 (..., H, W, 3) or None for state-only envs
    proprio: np.ndarray  # float32 (..., PROPRIO_DIM)
    desired_goal: np.ndarray  # float32 (..., 3)
    percept: np.ndarray | None = None  # float32 (..., percept_dim) in obs_mode="percept", else None


def actor_view(obs: Mapping[str, np.ndarray]) -> ActorObs:
    """Select the actor's keys from a full observation dict (the only sanctioned way)."""
    return ActorObs(image=obs.get(IMAGE), proprio=obs[PROPRIO], desired_goal=obs[DESIRED_GOAL],
                    percept=obs.get(PERCEPT))
