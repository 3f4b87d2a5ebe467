"""The Gymnasium environment: randomised Fetch manipulation with an actor/critic observation split.

Observation (``obs_mode="pixels"``; ``"state"`` drops ``image``; ``"percept"`` drops it and adds ``percept``,
what a perfect detector of the block and the marker would give, layout ``specs.PERCEPT_LAYOUT``)::

    image          uint8 (H, W, 3)   actor's camera (front by default); the goal is never drawn
    proprio        float32 (10,)     gripper pos, gripper vel * dt, finger pos, finger vel * dt
    desired_goal   float32 (3,)
    achieved_goal  float32 (3,)      privileged: the object (gripper for reach)
    state          float32 (25,)     privileged simulator state (10 for reach, 28 for peek_push), layout in specs.py

peek_push (see :class:`~robo_asym.envs.tasks.PeekSpec`): ``desired_goal`` is the midpoint of two goal pads
and does not say which pad counts; ``state`` does (``peek_side``). ``achieved_goal`` is the block position
minus the true pad's offset from that midpoint (:attr:`FetchEnv.goal_offset`), so that the one sparse reward
``-(||achieved - desired|| > threshold)`` scores the block against the true pad, and hindsight relabelling
needs no special case: a relabelled goal is an achieved goal of the same episode, so it keeps the episode's
side, which is what the marker showed in that episode's images. Relabelling across sides would pair a flag
seen on one side with a pad on the other and teach the actor to ignore the marker.

Every reset draws a :class:`~robo_asym.randomisation.DomainSample` from the env's own
``np_random`` and applies it (restoring the canonical model first), then draws the layout (block,
goal) and places the episode's distractors clear of it. With the dynamics group's latency, ``step``
applies the previous step's action (a zero action on an episode's first step). This module never
imports torch.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from robo_asym import specs
from robo_asym.envs.config import EnvConfig
from robo_asym.envs.tasks import get_task, mat2euler
from robo_asym.geometry import CameraGeometry
from robo_asym.randomisation import DomainModder, DomainSample, ImageNoise
from robo_asym.randomisation.groups.distractors import GRIPPER_RADIUS, keepouts
from robo_asym.rendering.renderer import CAMERAS, OffscreenRenderer
from robo_asym.rewards import sparse_goal_reward

RENDER_MODES = (None, "rgb_array")
ACTION_SCALE = 0.05  # metres of gripper displacement per unit action (gymnasium-robotics)
_GRIPPER_QUAT_DELTA = np.array([1.0, 0.0, 1.0, 0.0])
#: Keep-out radius of peek_push's marker for distractors (its plate and flags, with margin).
MARKER_RADIUS = 0.08


#: Column of ``eq_data`` where MuJoCo >= 4.0 marks a weld whose relative pose the compiler derived from
#: ``qpos0`` (no ``relpose`` in the XML); older versions have 11 columns and no such mark.
_WELD_DERIVED_COLUMN = 11


def pin_mocap_welds(model: mujoco.MjModel) -> None:
    """Weld every body-based weld with zero offset (the mocap drives the gripper directly) and keep it so.

    The scene's mocap weld has no ``relpose``, so the compiler derives one from ``qpos0`` (the gripper
    1.6 m from the mocap body). gymnasium-robotics' Fetch overwrites it with the identity, and so do we.
    From MuJoCo 4.0 on, ``mj_setConst`` recomputes a derived relative pose from ``qpos0`` (the compiler
    marks such welds with a nonzero ``eq_data[:, 11]``): the first ``mj_setConst`` after a mass change
    (dynamics group) or a new distractor (distractors group) would put the 1.6 m offset back, and the arm
    would chase a target it cannot reach. Clearing the mark makes the identity pose an explicit one that
    ``mj_setConst`` keeps; on MuJoCo < 4 (11 columns) ``mj_setConst`` never touches ``eq_data``.
    """
    for i in range(model.neq):
        if int(model.eq_type[i]) == int(mujoco.mjtEq.mjEQ_WELD):  # ints: enum comparisons changed in 3.12
            # anchor, relpos, relquat w (the compiled relquat x, y, z are 0)
            model.eq_data[i, :7] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
            if model.eq_data.shape[1] > _WELD_DERIVED_COLUMN:
                model.eq_data[i, _WELD_DERIVED_COLUMN] = 0.0


def _config_from(task: str | EnvConfig, options: Mapping[str, Any]) -> EnvConfig:
    if isinstance(task, EnvConfig):
        if options:
            raise ValueError(f"pass either an EnvConfig or options, not both (got {sorted(options)})")
        return task
    valid = [f.name for f in dataclasses.fields(EnvConfig) if f.name != "task"]
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown}; valid: {sorted([*valid, 'seed', 'render_mode'])}")
    return EnvConfig(task=task, **options)


class FetchEnv(gym.Env):
    """Randomised Fetch task. Build it with :func:`robo_asym.make`."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        task: str | EnvConfig = "push",
        *,
        seed: int | None = None,
        render_mode: str | None = None,
        **options: Any,
    ) -> None:
        """``task``: an :class:`EnvConfig`, or a task name with the EnvConfig fields as keywords."""
        if render_mode not in RENDER_MODES:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: {list(RENDER_MODES)}")
        config = _config_from(task, options)
        self.config = config
        self.task, self.split, self.strengths = get_task(config.task), config.split, config.strengths()
        from robo_asym.scenes import build_model

        self.obs_mode = config.obs_mode
        self.image_size = int(config.image_size)
        self.flicker = config.flicker
        config.check_percept_error("this env's actor")  # obs_mode is final here: an error must have a reader
        self.percept_bias, self.percept_noise = config.percept_bias_cm / 100, config.percept_noise_cm / 100
        self._percept_offset = np.zeros(3)
        self._percept_rng = np.random.default_rng(0)
        self.camera = config.camera
        self.render_mode = render_mode
        self.peek = self.task.peek
        self.model = build_model(has_object=self.task.has_object, gripper_actuated=self.task.gripper_actuated,
                                 peek=self.peek is not None)
        self.data = mujoco.MjData(self.model)
        self._bind_model()
        self._env_setup()
        self._build_spaces()

        self.goal = np.zeros(3)
        #: World offset of the goal that counts from ``desired_goal`` (nonzero only on peek_push): the true
        #: goal is ``desired_goal + goal_offset`` and the block is at ``achieved_goal + goal_offset``.
        self.goal_offset = np.zeros(3)
        self.peek_side = 0.0
        self.marker_xy = np.zeros(2)
        self.revealed = False
        self._ever_revealed = False  # peek_push: the actor acted on an observation that showed the flag
        self._shows_reveal = False  # the latest observation showed it (counted once an action follows it)
        self._max_lift = 0.0  # the block centre's highest point above its resting height, this episode
        self._max_grasped_lift = 0.0  # the same, at steps where both fingers touch the block
        self.domain: DomainSample | None = None
        self._steps = 0
        self._last_image: np.ndarray | None = None
        self._domain_rng = np.random.default_rng(0)
        self._noise: ImageNoise | None = None
        self._latency = False
        self._pending_action = np.zeros(specs.ACTION_DIM)
        if seed is not None:
            self.np_random, self._np_random_seed = gym.utils.seeding.np_random(seed)

    def set_strength(self, strength: float) -> None:
        """Scale every randomisation range by ``strength`` from the next reset on (a curriculum's knob; the
        config's ``group_strength`` and ``groups`` still apply)."""
        self.config = self.config.replace(strength=strength)
        self.strengths = self.config.strengths()

    def _bind_model(self) -> None:
        """Look up the ids the env uses and bind the renderer and the randomisation groups to the model."""
        m = self.model
        self._dt = self.task.n_substeps * m.opt.timestep
        self._grip_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "robot0:grip")
        self._gripper_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "robot0:gripper_link")
        self._obj_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "object0") if self.task.has_object else -1
        fingers = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"robot0:{s}_gripper_finger_joint") for s in "lr"]
        self._finger_qpos = np.array([m.jnt_qposadr[j] for j in fingers])
        self._finger_qvel = np.array([m.jnt_dofadr[j] for j in fingers])
        self._obj_qpos = (
            int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object0:joint")])
            if self.task.has_object
            else -1
        )
        geom = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
        #: Geoms of the two finger pads and of the block (-1 without an object): a grasp is both fingers on it.
        self._finger_geoms = tuple(geom(f"robot0:{s}_gripper_finger_link") for s in "rl")
        self._obj_geom = geom("object0") if self.task.has_object else -1
        if self.peek is not None:
            body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "peek_marker")
            self._marker_mocap = int(m.body_mocapid[body])
            self._flags = {side: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"peek_flag_{name}")
                           for side, name in ((1.0, "plus"), (-1.0, "minus"))}
        self.renderer: OffscreenRenderer | None = None
        if self.obs_mode == "pixels" or self.render_mode == "rgb_array":
            # Created lazily on first render: vector-env parents build an env only to read its spaces.
            self.renderer = OffscreenRenderer(m, self.image_size, self.image_size, self.camera,
                                              depth=self.config.image_kind == "depth")
        #: a depth camera's fine window (specs.encode_depth), looked up once; None for a colour camera
        self._depth_window = specs.depth_window(self.camera) if self.config.image_kind == "depth" else None
        cam_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, CAMERAS[self.camera])
        self._camera_id = cam_id
        if self.config.camera_fovy is not None:  # before the modder, so the camera group's defaults include it
            m.cam_fovy[cam_id] = self.config.camera_fovy
        self.modder = DomainModder(
            m,
            camera_id=cam_id,
            object_body="object0" if self.task.has_object else None,
            friction_geoms=("object0", "table0", "robot0:r_gripper_finger_link", "robot0:l_gripper_finger_link"),
            uploader=self.renderer,
        )

    def _build_spaces(self) -> None:
        self.obs_spec = self.task.obs_spec_for_mode(self.obs_mode, self.image_size)
        box = lambda n: spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)  # noqa: E731
        obs_spaces: dict[str, spaces.Space] = {}
        if self.obs_mode == "pixels":
            obs_spaces[specs.IMAGE] = spaces.Box(0, 255, shape=self.obs_spec.image_shape, dtype=np.uint8)
        obs_spaces[specs.PROPRIO] = box(specs.PROPRIO_DIM)
        obs_spaces[specs.DESIRED_GOAL] = box(3)
        obs_spaces[specs.ACHIEVED_GOAL] = box(3)
        obs_spaces[specs.STATE] = box(self.obs_spec.state_dim)
        if self.obs_spec.percept_dim:
            obs_spaces[specs.PERCEPT] = box(self.obs_spec.percept_dim)
        self.observation_space = spaces.Dict(obs_spaces)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(specs.ACTION_DIM,), dtype=np.float32)

    # ------------------------------------------------------------------ setup
    def _env_setup(self) -> None:
        """Move the gripper to its start pose once (gymnasium-robotics' ``_env_setup``) and keep the state."""
        m, d = self.model, self.data
        for name, value in self.task.initial_qpos.items():
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            adr = m.jnt_qposadr[j]
            d.qpos[adr : adr + len(value)] = value
        pin_mocap_welds(m)
        mujoco.mj_forward(m, d)
        target = np.array([-0.498, 0.005, -0.431 + self.task.gripper_extra_height]) + d.site_xpos[self._grip_site]
        d.mocap_pos[0] = target
        d.mocap_quat[0] = [1.0, 0.0, 1.0, 0.0]
        for _ in range(10):
            mujoco.mj_step(m, d, nstep=self.task.n_substeps)
        self.initial_gripper_xpos = d.site_xpos[self._grip_site].copy()
        self.height_offset = float(d.site_xpos[self._obj_site][2]) if self.task.has_object else 0.0
        self._initial = (d.time, d.qpos.copy(), d.qvel.copy(), d.mocap_pos.copy(), d.mocap_quat.copy())

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """``options={"peek_side": -1 | 1}`` (peek_push only) fixes which pad counts instead of the coin."""
        side = (options or {}).get("peek_side")
        if side is not None and self.peek is None:
            raise ValueError(f"options['peek_side'] is for peek_push only; this env's task is {self.task.name!r}")
        if side is not None and side not in (-1, 1):
            raise ValueError(f"options['peek_side'] must be -1 or 1 (or absent: a fair coin), got {side!r}")
        super().reset(seed=seed)
        # Two streams per episode, drawn with a fixed number of calls from np_random: the task layout
        # (object, goal) for a seed is then the same under every split and strength (paired transfer
        # comparisons), and the domain stream also drives per-step image noise and flicker.
        task_seed, domain_seed = self.np_random.integers(0, 2**63 - 1, size=2)
        rng = np.random.default_rng(int(task_seed))
        self._domain_rng = np.random.default_rng(int(domain_seed))
        self.domain = self.modder.sample(self.split, self.strengths, self._domain_rng)
        self.modder.apply(self.domain)
        self._noise = None
        if self.domain.noise and self.obs_mode == "pixels":
            if self._depth_window is not None:  # noise in metres: std levels of the fine depth channel
                near, far = self._depth_window
                self._noise = ImageNoise(self.domain.noise, self.obs_spec.image_shape[:2], self._domain_rng,
                                         depth_level_m=(far - near) / 255.0)
            else:
                self._noise = ImageNoise(self.domain.noise, self.obs_spec.image_shape, self._domain_rng)
        dynamics = self.domain.params.get("dynamics")
        self._latency = bool(getattr(dynamics, "latency", False))
        self._pending_action = np.zeros(specs.ACTION_DIM)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        t, qpos, qvel, mpos, mquat = self._initial
        d.time = t
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        d.mocap_pos[:] = mpos
        d.mocap_quat[:] = mquat
        block_xy = None
        if self.peek is not None:
            self._place_marker(rng)
        if self.task.has_object:
            xy = self.initial_gripper_xpos[:2]
            while np.linalg.norm(xy - self.initial_gripper_xpos[:2]) < 0.1 or self._near_marker(xy):
                xy = self.initial_gripper_xpos[:2] + rng.uniform(-self.task.obj_range, self.task.obj_range, size=2)
            d.qpos[self._obj_qpos : self._obj_qpos + 2] = xy
            block_xy = xy
        self.goal = self._sample_goal(rng)
        if self.peek is not None:
            drawn = 1.0 if rng.uniform() < 0.5 else -1.0  # drawn even when overridden: same stream either way
            self.peek_side = float(drawn if side is None else side)
            self.goal_offset = np.array([0.0, self.peek_side * self.peek.pad_offset, 0.0])
        self._place_distractors(block_xy)
        if self.percept_bias > 0 or self.percept_noise > 0:
            # a stream of their own, from the episode's domain seed: no other draw (flicker, noise) moves
            self._percept_rng = np.random.default_rng((int(domain_seed), 1))
            angle = self._percept_rng.uniform(0.0, 2 * np.pi)
            self._percept_offset = self.percept_bias * np.array([np.cos(angle), np.sin(angle), 0.0])
        mujoco.mj_forward(m, d)
        self._steps = 0
        self._ever_revealed, self._max_lift, self._max_grasped_lift = False, 0.0, 0.0
        obs = self._observe()
        return obs, {"is_success": self._success(obs), "domain": dict(self.domain.summary), "flicker": self._flickered}

    def _place_marker(self, rng: np.random.Generator) -> None:
        """peek_push: put the marker on the table top for this episode (``_observe`` sets the flags)."""
        p = self.peek
        jitter = rng.uniform(-p.marker_jitter, p.marker_jitter, size=2)
        self.marker_xy = self.initial_gripper_xpos[:2] + np.asarray(p.marker_offset) + jitter
        self.data.mocap_pos[self._marker_mocap] = [*self.marker_xy, self._table_top()]

    def _near_marker(self, xy: np.ndarray) -> bool:
        return self.peek is not None and bool(np.linalg.norm(xy - self.marker_xy) < self.peek.marker_clearance)

    def _table_top(self) -> float:
        return self.height_offset - 0.025  # the block's centre rests half its 5 cm height above the top

    def _show_flag(self, side: float | None) -> None:
        for s, geom in self._flags.items():
            self.model.geom_rgba[geom, 3] = 1.0 if s == side else 0.0

    def _update_reveal(self, grip_pos: np.ndarray) -> None:
        """peek_push: show the true side's flag while the gripper is above the marker."""
        p = self.peek
        self.revealed = bool(np.linalg.norm(grip_pos[:2] - self.marker_xy) < p.reveal_radius
                             and grip_pos[2] < self._table_top() + p.reveal_height)
        self._show_flag(self.peek_side if self.revealed else None)

    def _place_distractors(self, block_xy: np.ndarray | None) -> None:
        """Put this episode's distractors on the table, clear of the block, the goal and the gripper (on
        peek_push: of both pads, whichever counts, so that the clutter says nothing of the side, and of the
        marker and the way to it)."""
        params = self.domain.params.get("distractors")
        if params is None:
            return
        grip_xy = self.initial_gripper_xpos[:2]
        extra: list = []
        goal_xy = self.goal[:2]
        if self.peek is not None:
            pad = np.array([0.0, self.peek.pad_offset])
            goal_xy = self.goal[:2] + pad
            extra = [*keepouts(grip_xy, self.goal[:2] - pad, block_xy),
                     (grip_xy, self.marker_xy, GRIPPER_RADIUS), (self.marker_xy, self.marker_xy, MARKER_RADIUS)]
        placed = self.modder.groups["distractors"].place(
            params, self.data, gripper_xy=grip_xy, goal_xy=goal_xy, block_xy=block_xy, extra_keepouts=extra
        )
        self.domain.summary["distractors/placed"] = float(placed)

    def _sample_goal(self, rng: np.random.Generator) -> np.ndarray:
        t = self.task
        goal = self.initial_gripper_xpos[:3] + rng.uniform(-t.target_range, t.target_range, size=3)
        if self.peek is not None:  # the midpoint of the pads: both pads within push's goal range
            goal[1] = self.initial_gripper_xpos[1] + (goal[1] - self.initial_gripper_xpos[1]) * (
                (t.target_range - self.peek.pad_offset) / t.target_range)
        if t.has_object:
            goal += np.asarray(t.target_offset)
            goal[2] = self.height_offset
            if t.target_in_the_air and rng.uniform() < 0.5:
                goal[2] += rng.uniform(0, 0.45)
        return goal

    def step(self, action):
        if self.domain is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (specs.ACTION_DIM,):
            raise ValueError(f"action must have shape ({specs.ACTION_DIM},), got {np.shape(action)}")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:  # MuJoCo would only warn about QACC and go on with a broken state
            raise ValueError(f"action contains NaN or inf at index {bad.tolist()}: {a.tolist()}; "
                             "the env was not stepped")
        a = np.clip(a, -1.0, 1.0)
        self._ever_revealed |= self._shows_reveal  # this action follows that observation
        if self._latency:  # apply the previous step's action (zero on the first step)
            a, self._pending_action = self._pending_action, a
        m, d = self.model, self.data
        if self.task.gripper_actuated:
            d.ctrl[:] = d.qpos[self._finger_qpos] + a[3]
        d.mocap_pos[0] = d.xpos[self._gripper_body] + a[:3] * (ACTION_SCALE * self.domain.action_gain)
        d.mocap_quat[0] = d.xquat[self._gripper_body] + _GRIPPER_QUAT_DELTA
        mujoco.mj_step(m, d, nstep=self.task.n_substeps)
        if self.task.block_gripper:
            d.qpos[self._finger_qpos] = 0.0
            mujoco.mj_forward(m, d)
        self._steps += 1
        obs = self._observe()
        success = self._success(obs)
        reward = float(self.compute_reward(obs[specs.ACHIEVED_GOAL], obs[specs.DESIRED_GOAL], None))
        truncated = self._steps >= self.task.max_episode_steps
        info = {"is_success": success, "domain": dict(self.domain.summary), "flicker": self._flickered}
        return obs, reward, False, truncated, info

    def compute_reward(self, achieved_goal, desired_goal, info=None) -> np.ndarray:
        """Sparse reward -(distance > threshold), vectorised over any leading batch shape.

        ``info`` is accepted for the GoalEnv signature (None, a dict or a sequence of dicts) and unused.
        """
        return sparse_goal_reward(
            np.asarray(achieved_goal), np.asarray(desired_goal), self.task.distance_threshold
        )

    def camera_geometry(self) -> CameraGeometry:
        """The actor's camera as it is now, with this episode's camera draw: where it is, how it is turned and its
        field of view (robo_asym.geometry; ``geometry.project`` then gives where a world point appears in the
        image). Simulator truth, for labelling and recordings: never an actor's input."""
        c = self._camera_id
        return CameraGeometry(self.data.cam_xpos[c].copy(), self.data.cam_xmat[c].reshape(3, 3).copy(),
                              float(self.model.cam_fovy[c]), self.image_size)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._last_image is not None:
            return self._last_image.copy()
        if self.renderer is None:
            return None
        return self._encoded(self.renderer.render(self.data))

    def _encoded(self, frame: np.ndarray) -> np.ndarray:
        """A rendered frame as the actor's image: a depth map encoded (specs.encode_depth), colour as it is."""
        return frame if self._depth_window is None else specs.encode_depth(frame, self._depth_window)

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()

    def episode_events(self) -> dict[str, float]:
        """What the episode did so far besides succeed (evaluation reads it at the end; metres, or 0/1 flags).

        Tasks with an object: ``max_lift_m`` and ``final_lift_m``, the block centre's highest and current
        height above where it rests on the table (a tipped or knocked block counts too). pick_and_place also
        ``goal_height_m``, the goal's height above that (0: a table goal), ``max_grasped_lift_m``, the highest
        lift at a step where both fingers touched the block, and ``held`` (1: both touch it now). peek_push
        also ``peeked`` (1: an action followed an observation taken with the gripper above the marker on a
        step that was not flickered, so the actor could have seen the flag; the last observation, which no
        action follows, does not count; in pixel mode whether the flag is inside the camera's view is not
        checked) and ``decoy`` (1: the block is within the success threshold of the pad
        that does not count: the 50/50 gamble lost).
        """
        if not self.task.has_object:
            return {}
        block = self.data.site_xpos[self._obj_site]
        out = {"max_lift_m": self._max_lift, "final_lift_m": float(block[2] - self.height_offset)}
        if self.task.gripper_actuated:
            out["goal_height_m"] = float(self.goal[2] - self.height_offset)
            out["max_grasped_lift_m"] = self._max_grasped_lift
            out["held"] = float(self._grasped())
        if self.peek is not None:
            decoy = self.goal - self.goal_offset  # goal is desired_goal: the pads' midpoint
            out["peeked"] = float(self._ever_revealed)
            out["decoy"] = float(np.linalg.norm(block - decoy) < self.task.distance_threshold)
        return out

    def _grasped(self) -> bool:
        """Whether both fingers touch the block now (MuJoCo's contacts of the last step)."""
        d, obj = self.data, self._obj_geom
        touching = set()
        for c in d.contact[: d.ncon]:
            pair = (int(c.geom1), int(c.geom2))
            if obj in pair:
                touching.add(pair[1] if pair[0] == obj else pair[0])
        return all(f in touching for f in self._finger_geoms)

    # ------------------------------------------------------------------ observation
    def _success(self, obs: Mapping[str, np.ndarray]) -> float:
        d = np.linalg.norm(obs[specs.ACHIEVED_GOAL].astype(np.float64) - self.goal)
        return float(d < self.task.distance_threshold)

    def _site_velocity(self, site: int) -> tuple[np.ndarray, np.ndarray]:
        vel = np.empty(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, site, vel, 0)
        return vel[3:], vel[:3]  # linear, angular (world frame)

    def _observe(self) -> dict[str, np.ndarray]:
        d, dt = self.data, self._dt
        grip_pos = d.site_xpos[self._grip_site].copy()
        grip_velp, _ = self._site_velocity(self._grip_site)
        grip_velp = grip_velp * dt
        finger_pos = d.qpos[self._finger_qpos].copy()
        finger_vel = d.qvel[self._finger_qvel] * dt
        proprio = np.concatenate([grip_pos, grip_velp, finger_pos, finger_vel]).astype(np.float32)
        if self.task.has_object:
            obj_pos = d.site_xpos[self._obj_site].copy()
            obj_rot = mat2euler(d.site_xmat[self._obj_site].reshape(3, 3))
            obj_velp, obj_velr = self._site_velocity(self._obj_site)
            obj_velp = obj_velp * dt - grip_velp
            obj_velr = obj_velr * dt
            parts = [grip_pos, obj_pos, obj_pos - grip_pos, finger_pos, obj_rot, obj_velp, obj_velr, grip_velp,
                     finger_vel]
            if self.peek is not None:
                parts += [[self.peek_side], self.marker_xy]
                self._update_reveal(grip_pos)
            lift = float(obj_pos[2] - self.height_offset)
            self._max_lift = max(self._max_lift, lift)
            if self.task.gripper_actuated and self._grasped():
                self._max_grasped_lift = max(self._max_grasped_lift, lift)
            state = np.concatenate(parts)
            achieved = obj_pos - self.goal_offset
        else:
            state = np.concatenate([grip_pos, finger_pos, grip_velp, finger_vel])
            achieved = grip_pos
        obs: dict[str, np.ndarray] = {}
        self._flickered = False
        if self.obs_mode == "pixels":
            obs[specs.IMAGE] = self._actor_image()
        elif self.obs_mode == "percept":
            obs[specs.PERCEPT] = self._percept(obj_pos)
        # the flag counts as seen where the actor's input showed it: not on a flickered (blank) step
        self._shows_reveal = self.revealed and not self._flickered
        obs[specs.PROPRIO] = proprio
        obs[specs.DESIRED_GOAL] = self.goal.astype(np.float32)
        obs[specs.ACHIEVED_GOAL] = achieved.astype(np.float32)
        obs[specs.STATE] = state.astype(np.float32)
        return obs

    def _percept(self, obj_pos: np.ndarray) -> np.ndarray:
        """``obs_mode="percept"``: what the image shows, as numbers (:data:`robo_asym.specs.PERCEPT_LAYOUT`);
        all zeros on a flickered step, like the blank image. The block's position carries the episode's
        ``percept_bias_cm`` offset and a fresh ``percept_noise_cm`` draw (EnvConfig) when they are set."""
        if self.percept_bias > 0 or self.percept_noise > 0:
            obj_pos = obj_pos + self._percept_offset
            if self.percept_noise > 0:
                obj_pos = obj_pos + self._percept_rng.normal(0.0, self.percept_noise, 3)
        parts = [obj_pos]
        if self.peek is not None:
            parts += [self.marker_xy, [self.peek_side if self.revealed else 0.0]]
        percept = np.concatenate(parts).astype(np.float32)
        if self.flicker > 0 and self._domain_rng.random() < self.flicker:
            self._flickered = True
            percept[:] = 0.0
        return percept

    def _actor_image(self) -> np.ndarray:
        rng = self._domain_rng
        if self.flicker > 0 and rng.random() < self.flicker:
            self._flickered = True
            img = np.zeros((self.image_size, self.image_size, 3), dtype=np.uint8)
        else:
            img = self.renderer.render(self.data)
            if self._noise is not None:  # a depth map's noise is in metres, before it is encoded
                img = self._noise(img, rng)
            img = self._encoded(img)
        self._last_image = img
        return img
