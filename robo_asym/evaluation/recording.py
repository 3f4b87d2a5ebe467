"""Rollout recordings for rerun: camera, 3D scene, trajectories, actions, rewards, critic values,
success, finger positions, goal height and the episode's randomisation sample.

One schema for every recording (``robo-asym demo``'s expert rollouts, ``robo-asym eval --rerun`` and
the recordings ``train`` writes every ``rerun_every`` episodes): :data:`SCHEMA` lists the entities,
:data:`TIMELINES` the timelines, and :func:`schema_markdown` renders both as the README's table.

Per-step values are buffered and sent with ``send_columns``, one chunk per entity, instead of one
``log`` call per entity and step: at the end of the episode that takes the buffer past
:data:`FLUSH_BYTES` (short episodes share chunks) and at :meth:`RolloutRecorder.close`. A geom's
pose is sent only when it changed, so the table and the robot's base cost one row, not one per step.
The geoms' shapes and colours are read at every episode's first frame (randomisation changes them:
distractors appear, change shape and size or are parked, textures and colours are redrawn) and a
geom's row is sent only where its look changed: its whole shape, a mesh's colour alone (the other
fields of that row are null: not logged, so the mesh sent before stands), or the empty fields of the
archetype it no longer has. All of a geom's shape rows share one chunk, as its poses do.

One file per process: pass a distinct path per worker.
"""

from __future__ import annotations

import dataclasses
import functools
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
    Entity(f"{GEOMS}/<geom>", "Mesh3D, Boxes3D, Ellipsoids3D (spheres) or Cylinders3D; Transform3D",
           "at an episode's first frame where its shape or colour changed; pose when it changes",
           "the geoms MuJoCo draws (mesh, box, sphere and cylinder geoms in geom groups 0-2 with alpha > 0: robot, "
           "table, block, the episode's distractors) in world coordinates (m), coloured by their rgba times their "
           "texture's mean colour; a geom the episode does not draw (a parked distractor) is emptied"),
    Entity(GOAL_POINT, "Points3D", "per episode", "the desired goal (m); on peek_push the pad that counts"),
    Entity(f"{TRAJECTORY}/{{{','.join(TRAJECTORY_NAMES)}}}", "LineStrips3D", "per frame",
           "gripper, object (gripper on reach) and goal (peek_push: the pad that counts) positions so far in the "
           "episode (m)"),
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
        self._looks: dict[str, tuple | None] = {}  # geom entity path -> its last look sent (None: not drawn)
        self._pose_slot: dict[str, int] = {}  # geom entity path -> its row in _last_pos / _last_mat
        self._last_pos = np.zeros((0, 3))  # the last pose sent per slot (NaN: none)
        self._last_mat = np.zeros((0, 9))
        self._drawn: tuple[list[str], np.ndarray, np.ndarray] = ([], np.zeros(0, np.int64), np.zeros(0, np.int64))
        self._table_top = 0.0
        self._ep: dict[str, Any] | None = None
        self._source: dict[str, str] = {}
        self._pending: dict[tuple[str, str], _Column] = {}
        self._pending_bytes = 0
        self._dt = 0.04

    def set_source(self, **labels: str) -> None:
        """Label the episodes recorded from now on (e.g. ``run=..., weights=..., split=...``), so that
        one file can hold several rows of an evaluation and each episode says which it belongs to."""
        self._source = {_safe(k): str(v) for k, v in labels.items()}

    # ------------------------------------------------------------------ world
    def _log_world(self, env: Any) -> None:
        """Queue, at the episode's first frame, the row of each geom whose look differs from the last one
        sent: its whole shape, a mesh's colour alone, and the emptied fields of the archetype it no longer
        has (not drawn now, or another shape). Geoms are keyed by entity path, so one file may hold
        episodes of several envs (eval's rows and splits), even of different scenes."""
        m = env.model
        looks: dict[str, tuple | None] = {}
        geoms: dict[str, int] = {}
        tex_means: dict[int, np.ndarray] = {}
        for g in range(m.ngeom):
            name = _geom_name(m, g)
            if name == "table0":
                self._table_top = float(env.data.geom_xpos[g][2] + m.geom_size[g][2])
            path = f"{GEOMS}/{_safe(name)}"
            looks[path], geoms[path] = _look(m, g, tex_means), g
        for path in self._looks.keys() - looks.keys():  # a geom of an earlier env's scene only
            looks[path] = None
        for path, look in looks.items():
            prev = self._looks.get(path)
            if look == prev:
                continue
            row: dict[tuple[str, str], Any] = {}
            if prev is not None and (look is None or look[0] != prev[0]):
                archetype, fields = _ARCHETYPES[prev[0]]
                row.update({(archetype, f): [] for f in fields})
            if look is not None:
                if look[0] == "mesh" and prev is not None and prev[:2] == look[:2]:
                    row[("Mesh3D", "albedo_factor")] = np.uint8([look[2]])
                else:
                    row.update(_shape_row(m, geoms[path], look))
            self._add(path, _shape_columns, row, tag="shape")
            self._pending_bytes += sum(np.asarray(v).nbytes for v in row.values())
            self._looks[path] = look
        drawn = [path for path, look in looks.items() if look is not None and path in geoms]
        for path in drawn:
            self._pose_slot.setdefault(path, len(self._pose_slot))
        if len(self._pose_slot) > len(self._last_pos):
            grow = len(self._pose_slot) - len(self._last_pos)
            self._last_pos = np.concatenate([self._last_pos, np.full((grow, 3), np.nan)])
            self._last_mat = np.concatenate([self._last_mat, np.full((grow, 9), np.nan)])
        self._drawn = (drawn, np.array([geoms[p] for p in drawn], dtype=np.int64),
                       np.array([self._pose_slot[p] for p in drawn], dtype=np.int64))

    def _add(self, path: str, build: Callable[[Any, list], Any], value: Any, step: int | None = None,
             tag: str = "") -> None:
        step = self.global_step if step is None else step
        col = self._pending.get((path, tag))
        if col is None:
            col = self._pending[(path, tag)] = _Column(build)
        col.add(step, step * self._dt, value)

    def _log_poses(self, env: Any) -> None:
        """The poses of this episode's drawn geoms that differ from the last pose sent (latest-at: the
        viewer keeps showing the last pose sent, so unchanged poses are not sent)."""
        paths, ids, slots = self._drawn
        if not len(ids):
            return
        pos, mat = env.data.geom_xpos[ids], env.data.geom_xmat[ids]  # fancy indexing made copies
        changed = np.any(pos != self._last_pos[slots], axis=1) | np.any(mat != self._last_mat[slots], axis=1)
        self._last_pos[slots], self._last_mat[slots] = pos, mat
        for k in np.flatnonzero(changed):
            self._add(paths[k], _poses, (pos[k], mat[k].reshape(3, 3)))
        self._pending_bytes += 96 * int(changed.sum())

    # ------------------------------------------------------------------ episodes
    def begin_episode(self, env: Any, obs: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> None:
        self._dt = float(env.unwrapped._dt) if hasattr(env.unwrapped, "_dt") else 0.04
        self._log_world(env)
        self._ep = {"traj": {k: [] for k in TRAJECTORY_NAMES}, "steps": []}
        dom = {k: (v if isinstance(v, str) else float(v)) for k, v in info.get("domain", {}).items()}
        self.rec.log(f"{EPISODES}/{self.episodes}/domain",
                     self.rr.AnyValues(**{_safe(k): v for k, v in dom.items()}), static=True)
        if self._source:
            self.rec.log(f"{EPISODES}/{self.episodes}/source", self.rr.AnyValues(**self._source), static=True)
        self._add(GOAL_POINT, _points(TRAJECTORY_COLOURS["goal"], 0.02), self._goal_offset(env) + obs["desired_goal"])
        self._frame(env, obs)

    @staticmethod
    def _goal_offset(env: Any) -> np.ndarray:
        """World offset of the goal that counts from ``desired_goal`` (peek_push's true pad; zero elsewhere)."""
        return np.asarray(getattr(env.unwrapped, "goal_offset", np.zeros(3)), dtype=np.float64)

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
        offset = self._goal_offset(env)
        goal = offset + obs["desired_goal"]
        for name, value in zip(FINGER_NAMES, proprio[_FINGERS]):
            self._add(f"{FINGERS}/{name}", _scalars, float(value))
        self._add(GOAL_HEIGHT, _scalars, float(goal[2] - self._table_top))
        tr = self._ep["traj"]
        tr["gripper"].append(proprio[:3])
        tr["object"].append(offset + obs["achieved_goal"])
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
        for (path, _), col in self._pending.items():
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


#: Geom types drawn in the 3D view, by the archetype kind they are logged as.
_KIND_OF_TYPE = {7: "mesh", 6: "box", 2: "sphere", 5: "cylinder"}  # mjtGeom: MESH, BOX, SPHERE, CYLINDER
#: The archetype (rerun attribute) of each kind and its fields logged.
_ARCHETYPES = {
    "mesh": ("Mesh3D", ("vertex_positions", "triangle_indices", "vertex_normals", "albedo_factor")),
    "box": ("Boxes3D", ("half_sizes", "colors", "fill_mode")),
    "sphere": ("Ellipsoids3D", ("half_sizes", "colors", "fill_mode")),
    "cylinder": ("Cylinders3D", ("lengths", "radii", "colors", "fill_mode")),
}
_DEFAULT_GEOM_RGBA = (0.5, 0.5, 0.5, 1.0)


def _geom_name(m: Any, g: int) -> str:
    """Geom ``g``'s name (``geom<g>`` if it has none)."""
    import mujoco

    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"


@functools.cache
def _drawn_groups() -> np.ndarray:
    """The geom groups MuJoCo's renderer draws (its default ``mjvOption``, which the env's renderer uses)."""
    import mujoco

    return np.asarray(mujoco.MjvOption().geomgroup, dtype=bool)


def _rgb_texture(m: Any, mat: int) -> int:
    """The material's colour texture id, -1 if none."""
    tex = np.asarray(m.mat_texid[mat])
    return int(tex.reshape(-1)[1] if tex.size > 1 else tex.reshape(-1)[0])  # mjTEXROLE_RGB = 1


def _colour(m: Any, g: int, tex_means: dict[int, np.ndarray]) -> np.ndarray:
    """The geom's rgba as MuJoCo draws it (its own rgba unless it has a material and the default rgba), its
    rgb times the mean colour of the material's texture, if any; (4,) in [0, 1]."""
    rgba = np.asarray(m.geom_rgba[g], dtype=np.float64)
    mat = int(m.geom_matid[g])
    if mat < 0:
        return rgba
    if np.allclose(rgba, _DEFAULT_GEOM_RGBA):
        rgba = np.asarray(m.mat_rgba[mat], dtype=np.float64)
    tex = _rgb_texture(m, mat)
    if tex < 0:
        return rgba
    if tex not in tex_means:
        adr, nc = int(m.tex_adr[tex]), int(m.tex_nchannel[tex])
        pixels = m.tex_data[adr : adr + int(m.tex_height[tex]) * int(m.tex_width[tex]) * nc].reshape(-1, nc)
        tex_means[tex] = pixels[:, :3].mean(axis=0) / 255.0
    return np.concatenate([rgba[:3] * tex_means[tex], rgba[3:]])


def _look(m: Any, g: int, tex_means: dict[int, np.ndarray]) -> tuple | None:
    """What geom ``g`` looks like now: ``(kind, dims, colour)``, or None where the renderer does not draw it
    (a type the 3D view does not draw, a hidden geom group, zero alpha: e.g. a parked distractor)."""
    kind, group, groups = _KIND_OF_TYPE.get(int(m.geom_type[g])), int(m.geom_group[g]), _drawn_groups()
    if kind is None or not (0 <= group < len(groups) and groups[group]):
        return None
    colour = tuple(int(c) for c in np.round(np.clip(_colour(m, g, tex_means), 0.0, 1.0) * 255))
    if colour[3] == 0:
        return None
    size = np.asarray(m.geom_size[g], dtype=np.float32)
    dims = (int(m.geom_dataid[g]),) if kind == "mesh" else tuple(float(x) for x in size)
    return kind, dims, colour


def _shape_row(m: Any, g: int, look: tuple) -> dict[tuple[str, str], Any]:
    """A full row of the geom's archetype, ``(archetype, field) -> batch``, in the geom's frame."""
    kind, dims, colour = look
    colours = np.uint8([colour])
    if kind == "mesh":
        mid = dims[0]
        v0, nv = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
        f0, nf = m.mesh_faceadr[mid], m.mesh_facenum[mid]
        verts, faces = m.mesh_vert[v0 : v0 + nv], m.mesh_face[f0 : f0 + nf]
        fields = {"vertex_positions": np.asarray(verts, dtype=np.float32), "triangle_indices": np.asarray(faces),
                  "vertex_normals": _vertex_normals(verts, faces), "albedo_factor": colours}
    else:
        size = np.asarray(dims, dtype=np.float32)
        fields = {"colors": colours, "fill_mode": ["solid"]}
        if kind == "box":
            fields["half_sizes"] = size[None]
        elif kind == "sphere":
            fields["half_sizes"] = np.full((1, 3), size[0], dtype=np.float32)
        else:  # cylinder: MuJoCo's size is (radius, half-height), along the geom's z axis as rerun's
            fields.update(lengths=2.0 * size[1:2], radii=size[:1])
    archetype = _ARCHETYPES[kind][0]
    return {(archetype, name): value for name, value in fields.items()}


class _SparseColumn:
    """A component column with null rows (rows that do not log the component: latest-at skips them), as
    opposed to empty rows (which clear it)."""

    def __init__(self, column: Any, logged: np.ndarray) -> None:
        self.column, self.logged = column, logged

    def component_descriptor(self):
        return self.column.component_descriptor()

    def as_arrow_array(self):
        import pyarrow as pa

        arr = self.column.as_arrow_array()
        return pa.ListArray.from_arrays(arr.offsets, arr.values, mask=pa.array(~self.logged))


def _shape_columns(rr, rows):
    """The ``send_columns`` columns of one geom's shape rows (each ``(archetype, field) -> batch``; an
    empty batch clears the field, a field a row lacks is null there: not logged, the last one stands)."""
    keys = list(dict.fromkeys(key for row in rows for key in row))
    columns = []
    for archetype, name in keys:
        parts = [row[(archetype, name)] for row in rows if (archetype, name) in row]
        if name == "fill_mode":
            data: Any = [x for part in parts for x in part]
        else:
            nonempty = [np.asarray(part) for part in parts if len(part)]
            data = np.concatenate(nonempty) if nonempty else []
        lengths = [len(row.get((archetype, name), ())) for row in rows]
        logged = np.array([(archetype, name) in row for row in rows])
        (col,) = getattr(rr, archetype).columns(**{name: data}).partition(lengths)
        columns.append(col if logged.all() else _SparseColumn(col, logged))
    return columns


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
