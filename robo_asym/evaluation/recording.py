"""Rollout recordings for rerun: camera, 3D scene, trajectories, actions, rewards, critic values,
success and the episode's randomisation sample.

Entity layout (timelines ``step``: global step index across the file, ``sim_time``: step * control dt)::

    camera/image                  JPEG of the actor's image (what the policy saw, noise and flicker included)
    world/geoms/<geom>            robot, table and object geometry (static meshes/boxes) + a pose per step
    world/goal                    the desired goal (a point)
    world/trajectory/{gripper,object,goal}   positions per step
    action/{dx,dy,dz,gripper}     the executed action
    reward, success, critic/q     scalars per step (critic/q: the privileged critic's Q of the taken action)
    episode                       episode index per step
    episodes/<i>/domain           the episode's DomainSample summary (static AnyValues)
    episodes/<i>/source           what produced the episode, from :meth:`RolloutRecorder.set_source`
                                  (``robo-asym eval`` names the run row, its actor weights and the split)

One file per process: pass a distinct path per worker.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

ACTION_NAMES = ("dx", "dy", "dz", "gripper")


def default_blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="camera", name="actor camera"),
                rrb.TimeSeriesView(origin="action", name="actions"),
            ),
            rrb.Spatial3DView(origin="world", name="scene"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="critic", name="critic Q"),
                rrb.TimeSeriesView(contents=["reward", "success"], name="reward / success"),
            ),
        ),
        collapse_panels=True,
    )


class RolloutRecorder:
    """Writes episodes to one ``.rrd`` file. Use as a context manager or call :meth:`close`.

    The file is written to a temporary name and renamed on close, so a crash leaves no half file
    under the final name.
    """

    def __init__(self, path: str | Path, application_id: str = "robo_asym", jpeg_quality: int = 90) -> None:
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.name}.tmp")
        self.rec = rr.RecordingStream(application_id)
        self.rec.save(str(self._tmp), default_blueprint=default_blueprint())
        self.jpeg_quality = jpeg_quality
        self.global_step = 0
        self.episodes = 0
        self._scene_logged = False
        self._ep: dict[str, Any] | None = None
        self._source: dict[str, str] = {}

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
            if rgba[3] == 0:
                continue
            colour = (np.clip(rgba, 0, 1) * 255).astype(np.uint8)
            path = f"world/geoms/{_safe(name)}"
            gtype = m.geom_type[g]
            if gtype == mujoco.mjtGeom.mjGEOM_MESH:
                mid = m.geom_dataid[g]
                v0, nv = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
                f0, nf = m.mesh_faceadr[mid], m.mesh_facenum[mid]
                self.rec.log(path, rr.Mesh3D(vertex_positions=m.mesh_vert[v0 : v0 + nv],
                                             triangle_indices=m.mesh_face[f0 : f0 + nf], albedo_factor=colour),
                             static=True)
            elif gtype == mujoco.mjtGeom.mjGEOM_BOX:
                self.rec.log(path, rr.Boxes3D(half_sizes=[m.geom_size[g]], colors=[colour], fill_mode="solid"),
                             static=True)
            else:
                continue
            self._geoms = getattr(self, "_geoms", [])
            self._geoms.append((g, path))
        self._scene_logged = True

    def _log_poses(self, env: Any) -> None:
        d = env.data
        for g, path in self._geoms:
            self.rec.log(path, self.rr.Transform3D(translation=d.geom_xpos[g], mat3x3=d.geom_xmat[g].reshape(3, 3)))

    # ------------------------------------------------------------------ episodes
    def begin_episode(self, env: Any, obs: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> None:
        if not self._scene_logged:
            self._log_scene(env)
        self._dt = float(env.unwrapped._dt) if hasattr(env.unwrapped, "_dt") else 0.04
        self._ep = {"traj": {"gripper": [], "object": [], "goal": []}}
        dom = {k: (v if isinstance(v, str) else float(v)) for k, v in info.get("domain", {}).items()}
        self.rec.log(f"episodes/{self.episodes}/domain", self.rr.AnyValues(**{_safe(k): v for k, v in dom.items()}),
                     static=True)
        if self._source:
            self.rec.log(f"episodes/{self.episodes}/source", self.rr.AnyValues(**self._source), static=True)
        self._frame(env, obs)

    def _frame(self, env: Any, obs: Mapping[str, np.ndarray]) -> None:
        rr = self.rr
        self.rec.set_time("step", sequence=self.global_step)
        self.rec.set_time("sim_time", duration=self.global_step * self._dt)
        self.rec.log("episode", rr.Scalars(float(self.episodes)))
        if "image" in obs:
            self.rec.log("camera/image", rr.Image(obs["image"]).compress(jpeg_quality=self.jpeg_quality))
        self._log_poses(env)
        grip = np.asarray(obs["proprio"][:3], dtype=np.float64)
        goal = np.asarray(obs["desired_goal"], dtype=np.float64)
        obj = np.asarray(obs["achieved_goal"], dtype=np.float64)
        tr = self._ep["traj"]
        tr["gripper"].append(grip)
        tr["goal"].append(goal)
        tr["object"].append(obj)
        self.rec.log("world/goal", rr.Points3D([goal], radii=0.02, colors=[[255, 40, 40]]))
        for key, colour in (("gripper", [40, 160, 255]), ("object", [255, 200, 0]), ("goal", [255, 40, 40])):
            self.rec.log(f"world/trajectory/{key}", rr.LineStrips3D([np.stack(tr[key])], colors=[colour]))

    def step(self, env: Any, action: np.ndarray, reward: float, next_obs: Mapping[str, np.ndarray],
             info: Mapping[str, Any], q_value: float | None = None) -> None:
        """Log the action taken at the current frame, then advance to ``next_obs``."""
        rr = self.rr
        self._ep.setdefault("steps", []).append(self.global_step)
        for name, a in zip(ACTION_NAMES, np.asarray(action, dtype=np.float64)):
            self.rec.log(f"action/{name}", rr.Scalars(float(a)))
        self.rec.log("reward", rr.Scalars(float(reward)))
        self.rec.log("success", rr.Scalars(float(info.get("is_success", 0.0))))
        if q_value is not None:
            self.rec.log("critic/q", rr.Scalars(float(q_value)))
        self.global_step += 1
        self._frame(env, next_obs)

    def log_critic_values(self, q: np.ndarray) -> None:
        """Q of each executed action of the current episode, logged at the steps they were taken."""
        steps = self._ep.get("steps", []) if self._ep else []
        if len(q) != len(steps):
            raise ValueError(f"got {len(q)} critic values for {len(steps)} steps")
        for step, value in zip(steps, q):
            self.rec.set_time("step", sequence=step)
            self.rec.set_time("sim_time", duration=step * self._dt)
            self.rec.log("critic/q", self.rr.Scalars(float(value)))
        self.rec.set_time("step", sequence=self.global_step)

    def end_episode(self) -> None:
        self.episodes += 1
        self.global_step += 1  # a gap between episodes on the step timeline
        self._ep = None

    def close(self) -> Path:
        self.rec.flush()
        self.rec.disconnect()
        self._tmp.replace(self.path)
        return self.path

    def __enter__(self) -> RolloutRecorder:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name)
