"""Scripted controllers for reach, push, peek_push and pick-and-place.

They read the privileged ``state`` (object pose) and the goal: they are references and demo
sources, not policies a real robot could run. Actions follow the env's convention: xyz gripper
displacement in units of 5 cm (clipped to [-1, 1]) and a finger command (+1 open, -1 close).

Control latency (the env may apply each action one step late) turns the experts' one-step
proportional corrections (gain 1: the whole error in one step) into an oscillation, since a
proportional gain k with one step of delay is stable only for k < 1. The push expert, whose travel
height over the block leaves little margin, detects latency (:class:`LatencyDetector`) and then halves
its approach gain (:attr:`PushExpert.latency_gain`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from robo_asym import specs

_GRIP = slice(*specs.OBJECT_STATE_LAYOUT["grip_pos"])
_OBJ = slice(*specs.OBJECT_STATE_LAYOUT["object_pos"])
_FINGERS = slice(*specs.OBJECT_STATE_LAYOUT["finger_pos"])


_ACTION_SCALE = 0.05  # metres of commanded gripper displacement per unit action (the env's)


def _towards(current: np.ndarray, target: np.ndarray, gain: float = 1.0) -> np.ndarray:
    return np.clip((target - current) / _ACTION_SCALE * gain, -1.0, 1.0)


class LatencyDetector:
    """Tells whether the env applies actions one step late, from the first clear command.

    An episode with latency applies a zero action on its first step, so the gripper then moves less
    than a quarter of what it was told to; without latency it covers most of it. The first step whose
    command was clear (some xyz axis >= :attr:`min_command`) decides; until then :attr:`latency` is None.
    """

    min_command = 0.2

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.latency: bool | None = None
        self._prev_grip: np.ndarray | None = None
        self._prev_action = np.zeros(3)

    def observe(self, grip: np.ndarray) -> bool:
        """Update from this step's observed gripper position; True once latency has been seen."""
        commanded = float(np.abs(self._prev_action).max())
        if self.latency is None and self._prev_grip is not None and commanded >= self.min_command:
            moved = float(np.abs(grip - self._prev_grip).max())
            self.latency = moved < 0.25 * commanded * _ACTION_SCALE
        return bool(self.latency)

    def record(self, grip: np.ndarray, action: np.ndarray) -> None:
        """Remember this step's observed gripper position and the xyz action sent."""
        self._prev_grip = np.array(grip, dtype=np.float64)
        self._prev_action = np.array(action[:3], dtype=np.float64)

    def executed(self, action: np.ndarray) -> None:
        """The action the env was actually sent this step, when it was not the expert's own (a student's
        under DAgger, or the expert's plus noise): the next :meth:`observe` compares the motion with it."""
        self._prev_action = np.array(action[:3], dtype=np.float64)


class ReachExpert:
    """Move the gripper straight to the goal."""

    def reset(self) -> None:
        pass

    def executed(self, action: np.ndarray) -> None:
        """Nothing to update: reach's expert keeps no memory (the same interface as the others)."""

    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        grip = obs[specs.PROPRIO][0:3].astype(np.float64)
        out = np.zeros(4)
        out[:3] = _towards(grip, obs[specs.DESIRED_GOAL].astype(np.float64))
        return out.astype(np.float32)


class PushExpert:
    """Get behind the block (opposite the goal), lower, push along the block-goal line; re-approach
    when the block drifts off the line. Under control latency the approach gain drops to
    :attr:`latency_gain` (the push itself already uses 0.6)."""

    #: Proportional gain of the approach moves once latency has been detected (1 without it).
    latency_gain = 0.5

    def __init__(self, behind: float = 0.055, lateral_tolerance: float = 0.012) -> None:
        self.behind = behind
        self.lateral_tolerance = lateral_tolerance
        self.pushing = False
        self.latency = LatencyDetector()

    def reset(self) -> None:
        self.pushing = False
        self.latency.reset()

    def executed(self, action: np.ndarray) -> None:
        """Tell the expert what the env was sent after :meth:`act` (see :meth:`LatencyDetector.executed`);
        without it, latency is judged against the expert's own command even when another one ran."""
        self.latency.executed(action)

    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        s = obs[specs.STATE].astype(np.float64)
        gain = self.latency_gain if self.latency.observe(s[_GRIP]) else 1.0
        out = self._act(s[_GRIP], s[_OBJ], obs[specs.DESIRED_GOAL].astype(np.float64), gain)
        self.latency.record(s[_GRIP], out)
        return out.astype(np.float32)

    def _act(self, grip: np.ndarray, obj: np.ndarray, goal: np.ndarray, gain: float) -> np.ndarray:
        to_goal = goal[:2] - obj[:2]
        dist = float(np.linalg.norm(to_goal))
        out = np.zeros(4)
        if dist < 0.01:
            return out  # hold still: the block is on the goal
        u = to_goal / dist
        behind_xy = obj[:2] - u * self.behind
        rel = grip[:2] - obj[:2]
        along = float(rel @ u)  # negative: behind the block
        lateral = float(abs(rel[0] * u[1] - rel[1] * u[0]))
        if self.pushing and (lateral > self.lateral_tolerance * 2 or along > -0.01):
            self.pushing = False
        if not self.pushing:
            xy_err = float(np.linalg.norm(grip[:2] - behind_xy))
            low = obj[2] - 0.005
            high = obj[2] + 0.06
            if xy_err > 0.015:
                # Travel high when the block is between us and the target spot.
                target_z = high if (grip[2] < high - 0.02 and along > -self.behind * 0.6) or xy_err > 0.04 else low
                if grip[2] < high - 0.02 and along > -self.behind * 0.6:
                    out[:3] = _towards(grip, np.array([*grip[:2], high]), gain)
                else:
                    out[:3] = _towards(grip, np.array([*behind_xy, target_z]), gain)
            else:
                out[:3] = _towards(grip, np.array([*behind_xy, low]), gain)
                if abs(grip[2] - low) < 0.01:
                    self.pushing = True
        if self.pushing:
            # Aim the gripper at a point just past the goal along the line, correcting lateral drift.
            target = np.array([*(goal[:2] - u * (self.behind - 0.025)), obj[2] - 0.005])
            out[:3] = _towards(grip, target, 0.6)
            # Slow down near the goal so a light, slippery block does not slide past it.
            cap = float(np.clip(dist / 0.1, 0.2, 0.6))
            out[:2] = np.clip(out[:2], -cap, cap)
        return out


_SIDE = slice(*specs.PEEK_STATE_LAYOUT["peek_side"])
_MARKER = slice(*specs.PEEK_STATE_LAYOUT["marker_xy"])


class PeekPushExpert(PushExpert):
    """peek_push: first the detour (travel at the push expert's high height to above the marker, where
    the true pad's flag shows, and stay :attr:`look_steps` steps so the images hold it), then push the block
    to the pad that counts. It reads the side from the privileged state, as every expert here reads the
    block, but acts as a policy that had to look: its demonstrations show the detour."""

    look_steps = 2
    #: Aim this close (xy) to the marker's centre: inside the env's reveal radius with margin.
    marker_tolerance = 0.015

    def __init__(self, pad_offset: float | None = None) -> None:
        super().__init__()
        from robo_asym.envs.tasks import get_task

        self.pad_offset = get_task("peek_push").peek.pad_offset if pad_offset is None else pad_offset
        self.looked = 0

    def reset(self) -> None:
        super().reset()
        self.looked = 0

    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        s = obs[specs.STATE].astype(np.float64)
        grip, obj = s[_GRIP], s[_OBJ]
        gain = self.latency_gain if self.latency.observe(grip) else 1.0
        if self.looked < self.look_steps:
            marker = s[_MARKER]
            height = obj[2] + 0.06
            out = np.zeros(4)
            out[:3] = _towards(grip, np.array([*marker, height]), gain)
            if float(np.linalg.norm(grip[:2] - marker)) < self.marker_tolerance and abs(grip[2] - height) < 0.02:
                self.looked += 1
        else:
            pad = np.array([0.0, float(s[_SIDE][0]) * self.pad_offset, 0.0])
            goal = obs[specs.DESIRED_GOAL].astype(np.float64) + pad
            out = self._act(grip, obj, goal, gain)
        self.latency.record(grip, out)
        return out.astype(np.float32)


class PickAndPlaceExpert:
    """Open, descend over the block, close, lift and carry to the goal."""

    def __init__(self) -> None:
        self.phase = "approach"
        self.close_steps = 0

    def reset(self) -> None:
        self.phase = "approach"
        self.close_steps = 0

    def executed(self, action: np.ndarray) -> None:
        """Nothing to update: the phases follow the observed state (the same interface as the others)."""

    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        s = obs[specs.STATE].astype(np.float64)
        grip, obj, fingers = s[_GRIP], s[_OBJ], s[_FINGERS]
        goal = obs[specs.DESIRED_GOAL].astype(np.float64)
        out = np.zeros(4)
        xy_err = float(np.linalg.norm(grip[:2] - obj[:2]))
        if self.phase == "carry" and float(np.linalg.norm(grip - obj)) > 0.04:
            self.phase = "approach"  # dropped it
        if self.phase == "approach":
            out[3] = 1.0
            if xy_err > 0.01:
                out[:3] = _towards(grip, np.array([*obj[:2], max(obj[2] + 0.05, grip[2])]))
            else:
                out[:3] = _towards(grip, obj)
                if abs(grip[2] - obj[2]) < 0.008:
                    self.phase = "grasp"
                    self.close_steps = 0
        elif self.phase == "grasp":
            out[:3] = _towards(grip, obj)
            out[3] = -1.0
            self.close_steps += 1
            if self.close_steps >= 4:
                self.phase = "carry"
        if self.phase == "carry":
            out[:3] = _towards(grip, goal)
            out[3] = -1.0
        del fingers
        return out.astype(np.float32)


EXPERTS = {"reach": ReachExpert, "push": PushExpert, "peek_push": PeekPushExpert, "pick_and_place": PickAndPlaceExpert}


def scripted(task: str) -> ReachExpert | PushExpert | PeekPushExpert | PickAndPlaceExpert:
    """The scripted expert of a task: an object with ``reset()``, ``act(obs) -> np.ndarray (4,)`` and
    ``executed(action)`` (call it after ``act`` when the env was sent another action than the expert's)."""
    if task not in EXPERTS:
        raise ValueError(f"no scripted expert for task {task!r}; valid: {sorted(EXPERTS)}")
    return EXPERTS[task]()
