"""Rollout recordings for rerun: camera, 3D scene, trajectories, actions, rewards, critic values,
success, finger positions, goal height and the episode's randomisation sample.

One schema for every recording (``robo-asym demo``'s expert rollouts, ``robo-asym eval --rerun`` and
the recordings ``train`` writes every ``rerun_every`` episodes): :data:`SCHEMA` lists the entities,
:data:`TIMELINES` the timelines, and :func:`schema_markdown` renders both as the README's table.

Per-step values are buffered and sent with ``send_columns``, one chunk per entity, instead of one
``log`` call per entity and step: at the end of the episode that takes the buffer past
:data:`FLUSH_BYTES` (short episodes share chunks) and at :meth:`RolloutRecorder.close`. A geom's
pose is sent only when it changed, so the table and the robot's base cost one row, not one per step.

One file per process: pass a distinct path per worker.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from robo_asym import specs

# ---------------------------------------------------------------------------------------------- schema
STEP, SIM_TIME = "step", "sim_time"
IMAGE = "camera/image"
GEOMS = "world/geoms"
GOAL_POINT = "world/goal"
TRAJECTORY = "world/trajectory"
TRAJECTORY_NAMES = ("gripper", "object", "goal")
ACTION = "action"
ACTION_NAMES = ("dx", "dy", "dz", "gripper")
REWARD, SUCCESS, CRITIC_Q = "reward", "success", "critic/q"
FINGERS = "fingers"
FINGER_NAMES = ("left", "right")
GOAL_HEIGHT = "goal/height"
EPISODE = "episode"
EPISODES = "episodes"


@dataclasses.dataclass(frozen=True)
class Entity:
    """One row of the schema. ``path`` may hold ``{a,b}`` (one entity each) and ``<name>`` (one per value)."""

    path: str
    archetype: str
    when: str
    carries: str


TIMELINES: tuple[tuple[str, str, str], ...] = (
    (STEP, "sequence", "global step index across the file: frame t of an episode is at the episode's first "
                       "step + t, and one empty step separates episodes"),
    (SIM_TIME, "duration", "step x the env's control dt (0.04 s on Fetch)"),
)

#: Frames are the T+1 observations of an episode (reset, then one per ``env.step``); steps are its T
#: actions, each logged at the frame where it was taken.
SCHEMA: tuple[Entity, ...] = (
    Entity(IMAGE, "EncodedImage (JPEG)", "per frame", "the actor's image: what the policy saw, noise and flicker "
           "included"),
    Entity(f"{GEOMS}/<geom>", "Mesh3D or Boxes3D; Transform3D", "static; pose when it changes",
           "MuJoCo's visible mesh and box geoms (robot, table, block, distractors) in world coordinates (m)"),
    Entity(GOAL_POINT, "Points3D", "per episode", "the desired goal (m)"),
    Entity(f"{TRAJECTORY}/{{{','.join(TRAJECTORY_NAMES)}}}", "LineStrips3D", "per frame",
           "gripper, object (gripper on reach) and goal positions so far in the episode (m)"),
    Entity(f"{ACTION}/{{{','.join(ACTION_NAMES)}}}", "Scalars", "per step",
           "the action given to `env.step`: gripper displacement (x 5 cm) and finger command, in [-1, 1]"),
    Entity(REWARD, "Scalars", "per step", "the reward of that step's action (0 or -1)"),
    Entity(SUCCESS, "Scalars", "per step", "`is_success` after that step's action (0 or 1)"),
    Entity(CRITIC_Q, "Scalars", "per step", "the privileged critic's Q of the action taken; only where a critic "
           "exists (trained runs, not experts)"),
    Entity(f"{FINGERS}/{{{','.join(FINGER_NAMES)}}}", "Scalars", "per frame",
           "finger joint positions (m): about 0.05 each open, 0.024 holding the block, 0 closed on nothing "
           "(reach and push keep them closed)"),
    Entity(GOAL_HEIGHT, "Scalars", "per frame", "the goal's height above the table top (m); a goal on the table "
           "is the block's half height, 0.025"),
    Entity(EPISODE, "Scalars", "per frame", "the episode's index in the file"),
    Entity(f"{EPISODES}/<i>/domain", "AnyValues", "static", "episode i's randomisation sample (DomainSample "
           "summary: split, strengths, textures, colours, camera, lights, dynamics)"),
    Entity(f"{EPISODES}/<i>/source", "AnyValues", "static", "what produced episode i: `run`, `weights` and "
           "`split` (eval's row; `expert` weights for a scripted expert; train adds `env_steps`)"),
)


def entity_paths(episodes: int = 1, critic: bool = False) -> set[str]:
    """The concrete entity paths of a recording of ``episodes`` episodes, ``world/geoms/*`` left out
    (which geoms exist depends on the scene); ``critic``: whether ``critic/q`` is there."""
    out = set()
    for e in SCHEMA:
        if (e.path == CRITIC_Q and not critic) or e.path.startswith(GEOMS):
            continue
        for path in _expand(e.path):
            if "<i>" in path:
                out.update("/" + path.replace("<i>", str(i)) for i in range(episodes))
            else:
                out.add("/" + path)
    return out


def _expand(path: str) -> list[str]:
    m = re.search(r"\{([^}]*)\}", path)
    if m is None:
        return [path]
    return [p for name in m.group(1).split(",") for p in _expand(path[: m.start()] + name + path[m.end():])]


def schema_markdown() -> str:
    """The schema as the Markdown tables of the README's recordings section."""
    lines = ["| entity | archetype | logged | carries |", "|---|---|---|---|"]
    lines += [f"| `{e.path}` | {e.archetype} | {e.when} | {e.carries} |" for e in SCHEMA]
    lines += ["", "| timeline | kind | meaning |", "|---|---|---|"]
    lines += [f"| `{name}` | {kind} | {meaning} |" for name, kind, meaning in TIMELINES]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------- blueprint
#: The 3D view's default eye (world coordinates, m): in front of the table, to the right and above, on
#: the workspace (table top at z = 0.4 around (1.3, 0.75); the robot's base at x = 0.7).
EYE_POSITION = (2.0, 1.3, 1.25)
EYE_TARGET = (1.15, 0.75, 0.6)
FLUSH_BYTES = 2 << 20


def default_blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin=IMAGE.split("/")[0], name="actor camera"),
                rrb.TimeSeriesView(origin=ACTION, name="actions"),
            ),
            rrb.Spatial3DView(
                origin="world", name="scene",
                eye_controls=rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=EYE_POSITION,
                                               look_target=EYE_TARGET, eye_up=(0.0, 0.0, 1.0)),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="critic", name="critic Q"),
                rrb.TimeSeriesView(contents=[REWARD, SUCCESS], name="reward / success"),
                rrb.TimeSeriesView(contents=[f"{FINGERS}/**", GOAL_HEIGHT], name="fingers / goal height (m)"),
            ),
            column_shares=[1, 2, 1],
        ),
        collapse_panels=True,
    )


# ---------------------------------------------------------------------------------------------- recorder
class _Column:
    """Rows of one entity waiting for ``send_columns``: their steps, sim times and values."""

    def __init__(self, build: Callable[[Any, list], Any]) -> None:
        self.build = build
        self.steps: list[int] = []
        self.times: list[float] = []
        self.rows: list[Any] = []

    def add(self, step: int, time: float, value: Any) -> None:
        self.steps.append(step)
        self.times.append(time)
        self.rows.append(value)


def _scalars(rr, rows):
    return rr.Scalars.columns(scalars=np.asarray(rows, dtype=np.float64))


def _jpegs(rr, rows):
    return rr.EncodedImage.columns(blob=rows, media_type=["image/jpeg"] * len(rows))


def _poses(rr, rows):
    return rr.Transform3D.columns(translation=np.stack([t for t, _ in rows]), mat3x3=np.stack([m for _, m in rows]))


def _strips(colour):
    return lambda rr, rows: rr.LineStrips3D.columns(strips=rows, colors=np.tile(np.uint8(colour), (len(rows), 1)))


def _points(colour, radius):
    return lambda rr, rows: rr.Points3D.columns(positions=np.stack(rows), radii=np.full(len(rows), radius),
                                                colors=np.tile(np.uint8(colour), (len(rows), 1)))


TRAJECTORY_COLOURS = {"gripper": (40, 160, 255), "object": (255, 200, 0), "goal": (255, 40, 40)}
_FINGERS = slice(*specs.PROPRIO_LAYOUT["finger_pos"])


class RolloutRecorder:
    """Writes episodes to one ``.rrd`` file in the schema :data:`SCHEMA`. Use as a context manager or
    call :meth:`close`. Drive it with :meth:`begin_episode` (after ``reset``), :meth:`step` (after each
    ``env.step``), optionally :meth:`log_critic_values`, and :meth:`end_episode`.

    The file is written to a temporary name and renamed on close, so a crash leaves no half file
    under the final name.
    """

    def __init__(self, path: str | Path, application_id: str = "robo_asym", jpeg_quality: int = 90,
                 flush_bytes: int = FLUSH_BYTES) -> None:
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.name}.tmp")
        self.rec = rr.RecordingStream(application_id)
        self.rec.save(str(self._tmp), default_blueprint=default_blueprint())
        self.jpeg_quality = jpeg_quality
        self.flush_bytes = flush_bytes
        self.global_step = 0
        self.episodes = 0
        self._scene_logged = False
        self._geoms: list[tuple[int, str]] = []
        self._geom_ids = np.zeros(0, dtype=np.int64)
        self._last_pose: tuple[np.ndarray, np.ndarray] | None = None
        self._table_top = 0.0
        self._ep: dict[str, Any] | None = None
        self._source: dict[str, str] = {}
        self._pending: dict[str, _Column] = {}
        self._pending_bytes = 0
        self._dt = 0.04

    def set_source(self, **labels: str) -> None:
        """Label the episodes recorded from now on (e.g. ``run=..., weights=..., split=...``), so that
        one file can hold several rows of an evaluation and each episode says which it belongs to."""
        self._source = {_safe(k): str(v) for k, v in labels.items()}

    # ------------------------------------------------------------------ scene
    def _log_scene(self, env: Any) -> None:
        import mujoco

        rr, m = self.rr, env.model
        for g in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
            rgba = m.geom_rgba[g].copy()
            if m.geom_matid[g] >= 0:
                rgba = m.mat_rgba[m.geom_matid[g]].copy()
            if name == "table0":
                self._table_top = float(env.data.geom_xpos[g][2] + m.geom_size[g][2])
            if rgba[3] == 0:
                continue
            colour = (np.clip(rgba, 0, 1) * 255).astype(np.uint8)
            path = f"{GEOMS}/{_safe(name)}"
            gtype = m.geom_type[g]
            if gtype == mujoco.mjtGeom.mjGEOM_MESH:
                mid = m.geom_dataid[g]
                v0, nv = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
                f0, nf = m.mesh_faceadr[mid], m.mesh_facenum[mid]
                verts, faces = m.mesh_vert[v0 : v0 + nv], m.mesh_face[f0 : f0 + nf]
                self.rec.log(path, rr.Mesh3D(vertex_positions=verts, triangle_indices=faces,
                                             vertex_normals=_vertex_normals(verts, faces), albedo_factor=colour),
                             static=True)
            elif gtype == mujoco.mjtGeom.mjGEOM_BOX:
                self.rec.log(path, rr.Boxes3D(half_sizes=[m.geom_size[g]], colors=[colour], fill_mode="solid"),
                             static=True)
            else:
                continue
            self._geoms.append((g, path))
        self._geom_ids = np.array([g for g, _ in self._geoms], dtype=np.int64)
        self._scene_logged = True

    def _add(self, path: str, build: Callable[[Any, list], Any], value: Any, step: int | None = None) -> None:
        step = self.global_step if step is None else step
        col = self._pending.get(path)
        if col is None:
            col = self._pending[path] = _Column(build)
        col.add(step, step * self._dt, value)

    def _log_poses(self, env: Any) -> None:
        if not self._geoms:
            return
        d, ids = env.data, self._geom_ids
        pos, mat = d.geom_xpos[ids], d.geom_xmat[ids]
        if self._last_pose is None:
            changed = np.ones(len(ids), dtype=bool)
        else:  # latest-at: the viewer keeps showing the last pose sent, so unchanged poses are not sent
            changed = np.any(pos != self._last_pose[0], axis=1) | np.any(mat != self._last_pose[1], axis=1)
        self._last_pose = (pos, mat)  # fancy indexing made copies
        for k in np.flatnonzero(changed):
            self._add(self._geoms[k][1], _poses, (pos[k], mat[k].reshape(3, 3)))
        self._pending_bytes += 96 * int(changed.sum())

    # ------------------------------------------------------------------ episodes
    def begin_episode(self, env: Any, obs: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> None:
        if not self._scene_logged:
            self._log_scene(env)
        self._dt = float(env.unwrapped._dt) if hasattr(env.unwrapped, "_dt") else 0.04
        self._ep = {"traj": {k: [] for k in TRAJECTORY_NAMES}, "steps": []}
        dom = {k: (v if isinstance(v, str) else float(v)) for k, v in info.get("domain", {}).items()}
        self.rec.log(f"{EPISODES}/{self.episodes}/domain",
                     self.rr.AnyValues(**{_safe(k): v for k, v in dom.items()}), static=True)
        if self._source:
            self.rec.log(f"{EPISODES}/{self.episodes}/source", self.rr.AnyValues(**self._source), static=True)
        goal = np.asarray(obs["desired_goal"], dtype=np.float64)
        self._add(GOAL_POINT, _points(TRAJECTORY_COLOURS["goal"], 0.02), goal)
        self._frame(env, obs)

    def _frame(self, env: Any, obs: Mapping[str, np.ndarray]) -> None:
        import cv2

        self._add(EPISODE, _scalars, float(self.episodes))
        if "image" in obs:
            ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(np.ascontiguousarray(obs["image"]), cv2.COLOR_RGB2BGR),
                                    [cv2.IMWRITE_JPEG_QUALITY, int(self.jpeg_quality)])
            if not ok:
                raise RuntimeError("JPEG encoding of the camera image failed")
            self._add(IMAGE, _jpegs, jpeg.tobytes())
            self._pending_bytes += jpeg.nbytes
        self._log_poses(env)
        proprio = np.asarray(obs["proprio"], dtype=np.float64)
        goal = np.asarray(obs["desired_goal"], dtype=np.float64)
        for name, value in zip(FINGER_NAMES, proprio[_FINGERS]):
            self._add(f"{FINGERS}/{name}", _scalars, float(value))
        self._add(GOAL_HEIGHT, _scalars, float(goal[2] - self._table_top))
        tr = self._ep["traj"]
        tr["gripper"].append(proprio[:3])
        tr["object"].append(np.asarray(obs["achieved_goal"], dtype=np.float64))
        tr["goal"].append(goal)
        for key in TRAJECTORY_NAMES:
            self._add(f"{TRAJECTORY}/{key}", _strips(TRAJECTORY_COLOURS[key]), np.stack(tr[key]))
        self._pending_bytes += 120 + 72 * len(tr["gripper"])

    def step(self, env: Any, action: np.ndarray, reward: float, next_obs: Mapping[str, np.ndarray],
             info: Mapping[str, Any], q_value: float | None = None) -> None:
        """Log the action taken at the current frame, then advance to ``next_obs``."""
        self._ep["steps"].append(self.global_step)
        for name, a in zip(ACTION_NAMES, np.asarray(action, dtype=np.float64)):
            self._add(f"{ACTION}/{name}", _scalars, float(a))
        self._add(REWARD, _scalars, float(reward))
        self._add(SUCCESS, _scalars, float(info.get("is_success", 0.0)))
        if q_value is not None:
            self._add(CRITIC_Q, _scalars, float(q_value))
        self.global_step += 1
        self._frame(env, next_obs)

    def log_critic_values(self, q: np.ndarray) -> None:
        """Q of each executed action of the current episode, logged at the steps they were taken."""
        steps = self._ep.get("steps", []) if self._ep else []
        if len(q) != len(steps):
            raise ValueError(f"got {len(q)} critic values for {len(steps)} steps")
        for step, value in zip(steps, q):
            self._add(CRITIC_Q, _scalars, float(value), step=step)

    def end_episode(self) -> None:
        self.episodes += 1
        self.global_step += 1  # a gap between episodes on the step timeline
        self._ep = None
        if self._pending_bytes >= self.flush_bytes:
            self.flush()

    def flush(self) -> None:
        """Send every buffered row: one ``send_columns`` call (one chunk) per entity."""
        rr = self.rr
        for path, col in self._pending.items():
            order = np.argsort(np.asarray(col.steps), kind="stable")
            rows = [col.rows[i] for i in order]
            self.rec.send_columns(path, indexes=[rr.TimeColumn(STEP, sequence=np.asarray(col.steps)[order]),
                                                 rr.TimeColumn(SIM_TIME, duration=np.asarray(col.times)[order])],
                                  columns=col.build(rr, rows))
        self._pending = {}
        self._pending_bytes = 0

    def close(self) -> Path:
        self.flush()
        self.rec.flush()
        self.rec.disconnect()
        self._tmp.replace(self.path)
        return self.path

    def __enter__(self) -> RolloutRecorder:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (the viewer shades a mesh only when it has normals)."""
    v = np.asarray(verts, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    face_n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], face_n)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return (n / np.where(length > 0, length, 1.0)).astype(np.float32)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name)
