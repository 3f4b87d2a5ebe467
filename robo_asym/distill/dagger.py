"""DAgger (Ross, Gordon & Bagnell 2011): distil a privileged teacher into the image student.

Iteration ``i`` (of ``iterations``):

1. **Roll out the mixture.** Each episode, per environment, the teacher drives with probability
   ``beta_i = beta0 * beta_decay**i``, else the student drives (no exploration noise). The choice is
   made **per episode**, not per step, so the student's ``prev_action`` history is one policy's, and
   a teacher episode is a clean demonstration.
2. **Label every visited step** with the teacher's action (the teacher reads the full observation,
   privileged ``state`` included; the student never does, see :mod:`robo_asym.distill.data`).
3. **Aggregate**: every episode of every iteration is kept (:class:`~robo_asym.distill.data.LabelledReplay`),
   with its executed actions (the student's ``prev_action`` input) and the labels alongside.
4. **Train** the student for ``updates_per_iteration`` Adam steps of the supervised loss (with the
   auxiliary block-position regression, ``agent.aux_weight``; :mod:`robo_asym.distill.data`) on windows
   sampled as the RL replay samples them (``seq_len``, ``burn_in``), augmented as in RL training. The
   Polyak target actor follows the online one at rate ``agent.tau`` after every step.

The normalisers are updated from the actor-view keys of each new episode (proprio, desired goal).

**A module student** (``percept_module``): the envs render the camera, a frozen perception module reads
each frame with the gripper's position, and the student is a ``recurrent-percept`` actor that sees only
that estimate of the block (:class:`~robo_asym.train.collect.ModulePerceptPool`, as ``train
--percept-module`` does), so it learns the teacher's actions with the module's own errors in its input.
The teacher still reads the true state. The aggregate holds the estimates, not the images, and each update
trains the small recurrent controller only. Export writes the composed pixel policy (module + student).

The run directory has ``train``'s layout: ``config.json``, ``metrics.jsonl`` (one row per iteration,
with the in-run evaluations on ``eval_splits``), ``checkpoints/latest.pt`` (after every iteration)
and ``final.pt``, and ``summary.json``. A checkpoint is a training checkpoint whose agent is an
:class:`~robo_asym.algorithms.td3.AsymmetricAgent` with the student as its actor (its critic is
never trained), so ``robo-asym eval`` / ``export`` and :func:`robo_asym.deploy.export.load_agent`
read it unchanged; the ``distill`` entry holds the distillation's own config and state.

Resume: every ``latest.pt`` (written after each iteration) comes with the whole aggregate
(``checkpoints/aggregate-NNNN.npz``: episodes and labels) and every generator's state, so
``--resume`` continues exactly as the uninterrupted run would (on the same device). Ctrl-C stops at
once (there is no finish-the-iteration grace as in ``train``): the resume then repeats the
interrupted iteration from the last ``latest.pt``. Each checkpoint rewrites the aggregate whole
(about 1 MiB per 84 px episode).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

import robo_asym
from robo_asym.algorithms.learner import check_finite
from robo_asym.algorithms.td3 import AsymmetricAgent
from robo_asym.config import TrainConfig
from robo_asym.distill.config import DistillConfig
from robo_asym.distill.data import LabelledReplay, episode_error, student_loss
from robo_asym.distill.teacher import load_teacher
from robo_asym.envs.tasks import get_task
from robo_asym.io import atomic_write_json, git_revision, machine_info
from robo_asym.logging import make_logger
from robo_asym.specs import ACHIEVED_GOAL, DESIRED_GOAL, PERCEPT, PROPRIO
from robo_asym.train.checkpoint import SCHEMA_VERSION, load_checkpoint, save_checkpoint
from robo_asym.train.collect import EnvPool, EpisodeBuffer, ModulePerceptPool
from robo_asym.train.loop import (
    check_replay_memory,
    check_run_dir,
    drop_rows_after,
    evaluate_splits,
    note_run_end,
    prepare_compute,
    read_init_encoder,
)


def train_config_for(cfg: DistillConfig) -> TrainConfig:
    """The :class:`TrainConfig` that describes a distilled run to every reader of training runs
    (``load_agent``, ``eval``, ``export``): same world, student architecture, batch and eval settings."""
    k = cfg.num_envs
    episodes = cfg.iterations * math.ceil(cfg.episodes_per_iteration / k) * k
    return TrainConfig(
        env=cfg.env, total_steps=episodes * cfg.episode_steps, num_envs=k, seed=cfg.seed, warmup_steps=0,
        batch_size=cfg.batch_size, seq_len=cfg.seq_len, burn_in=cfg.burn_in,
        replay_capacity=episodes * cfg.episode_steps, eval_every=0, eval_episodes=cfg.eval_episodes,
        eval_splits=cfg.eval_splits, eval_weights=cfg.eval_weights, device=cfg.device,
        torch_threads=cfg.torch_threads, agent=cfg.agent, init_encoder=cfg.init_encoder,
        percept_module=cfg.percept_module,
    )


def _load_resumable(run_dir: Path) -> dict[str, Any]:
    ckpt = load_checkpoint(run_dir / "checkpoints" / "latest.pt")
    if "distill" not in ckpt:
        raise ValueError(f"{run_dir} is a training run, not a distillation; continue it with robo-asym train --resume")
    return ckpt


def _derive_seeds(seed: int) -> dict[str, int]:
    names = ("envs", "sampling", "torch", "mixture")
    children = np.random.SeedSequence(seed).spawn(len(names))
    return {n: int(c.generate_state(1, dtype=np.uint32)[0]) for n, c in zip(names, children)}


class Distiller:
    """Builds one distillation run; :meth:`run` does all iterations.

    ``teacher``: ``"expert"``, a state-actor run directory, or any object with ``reset(K)`` and
    ``act(obs, first) -> (K, A)`` (a :class:`~robo_asym.evaluation.core.RolloutPolicy`).
    Every check (config, teacher, run directory, memory, device) runs before any env exists.
    """

    def __init__(self, cfg: DistillConfig | None, run_dir: str | Path, *, teacher: Any = None, resume: bool = False,
                 overwrite: bool = False, progress: bool = True) -> None:
        self.run_dir = Path(run_dir)
        ckpt = _load_resumable(self.run_dir) if resume else None
        if ckpt is not None:
            cfg = DistillConfig.from_dict(ckpt["distill"]["config"])
            teacher = ckpt["distill"]["teacher"] if teacher is None else teacher
        elif not isinstance(cfg, DistillConfig):
            raise ValueError(f"cfg must be a DistillConfig (unless resuming), got {type(cfg).__name__}")
        teacher = "expert" if teacher is None else teacher
        self.teacher_name = teacher if isinstance(teacher, str) else type(teacher).__name__
        self.teacher = load_teacher(teacher, cfg.task) if isinstance(teacher, str) else teacher
        if not resume:
            check_run_dir(self.run_dir, overwrite)
        if cfg.percept_module and ckpt is None:  # the absolute path: the run resumes and evaluates from any folder
            cfg = dataclasses.replace(cfg, percept_module=str(Path(cfg.percept_module).resolve()))
        self.cfg, self.train_cfg = cfg, train_config_for(cfg)
        self.perception = None
        if cfg.percept_module:  # read and checked before anything is written; a resume needs the same file
            from robo_asym.deploy.export import run_perception

            self.perception = run_perception(self.train_cfg, ckpt.get("percept_module_sha256", "")
                                             if ckpt is not None else None)
        self.task = get_task(cfg.task)
        self.obs_spec = self.task.obs_spec_for_mode(cfg.env.obs_mode, cfg.env.image_size)
        check_replay_memory(self.train_cfg, self.obs_spec, self.task.max_episode_steps)
        encoder = read_init_encoder(self.train_cfg, self.obs_spec, "distill") if ckpt is None and cfg.init_encoder \
            else None
        self.device = prepare_compute(self.train_cfg, self.run_dir, resume=resume, overwrite=overwrite,
                                      command="distill")
        seeds = _derive_seeds(cfg.seed)
        self.generator = torch.Generator(device="cpu").manual_seed(seeds["torch"])
        self.rng = np.random.default_rng(seeds["sampling"])
        self.mix_rng = np.random.default_rng(seeds["mixture"])
        # The critic exists only so that the checkpoint is an ordinary agent checkpoint; it is never trained.
        self.agent = AsymmetricAgent(self.train_cfg.agent, self.obs_spec, self.device, self.generator)
        self.policy = self.agent.policy
        if encoder is not None:  # loaded in place: every optimiser holding these parameters sees the new weights
            self.policy.init_encoder(encoder)
            read = encoder.get("meta", {}).get("error_cm", {})
            print(f"student encoder from {cfg.init_encoder}" + (f" (block error, cm: {read})" if read else ""))
        # The auxiliary head is the agent's own (saved with it). A run checkpointed before the head was
        # trained here resumes without it, as it ran.
        self.aux_head = self.agent.learner.aux_head
        if ckpt is not None and not ckpt["distill"].get("aux", False):
            self.aux_head = None
        self.params = self.policy.trainable_actor_parameters()
        self.params += list(self.aux_head.parameters()) if self.aux_head is not None else []
        self.opt = torch.optim.Adam(self.params, lr=cfg.lr, eps=cfg.agent.adam_eps)
        self.data = LabelledReplay(self.obs_spec, self.train_cfg.replay_capacity // cfg.episode_steps,
                                   self.task.max_episode_steps)
        self.pool = EnvPool(cfg.env, cfg.num_envs, seeds["envs"]) if self.perception is None else \
            ModulePerceptPool(cfg.env, cfg.num_envs, seeds["envs"], self.perception)
        self.iteration, self.env_steps, self.episodes, self.updates = 0, 0, 0, 0
        self._new_slots: list[int] = []  # aggregate slots of the iteration being collected
        self.wall_before = 0.0  # seconds of the sittings before this one (set by a resume)
        self.t_start: float | None = None  # when this sitting's run() began
        self.evals: list[dict[str, Any]] = []
        self.progress = progress
        self._aggregate: str | None = None  # the aggregate file of the last checkpoint
        if ckpt is not None:
            self._restore(ckpt)
        else:
            self._write_config()
        self.logger = make_logger(self.run_dir)

    def _write_config(self) -> None:
        cfg = self.cfg
        atomic_write_json(self.run_dir / "config.json", {
            "config": self.train_cfg.to_dict(), "distill": cfg.to_dict(), "teacher": self.teacher_name,
            "seed": cfg.seed, "version": robo_asym.__version__, "schema": SCHEMA_VERSION,
            "revision": git_revision(), "machine": machine_info(), "device": str(self.device),
            "obs_spec": self.obs_spec.to_dict(),
            **({"percept_module_sha256": self.perception.sha256} if self.perception is not None else {}),
        })

    def _restore(self, ckpt: dict[str, Any]) -> None:
        """Continue from an iteration boundary: networks, optimiser, counters, every generator, the aggregate."""
        d = ckpt["distill"]
        self.agent.load_state_dict(ckpt["agent"])
        self.opt.load_state_dict(d["student_opt"])
        self.iteration, self.updates = int(d["iteration"]), int(d["updates"])
        self.wall_before = float(d.get("wall_s", 0.0))
        self.env_steps, self.episodes = int(ckpt["env_steps"]), int(ckpt["episodes"])
        self.rng.bit_generator.state = ckpt["rng"]["replay"]
        self.mix_rng.bit_generator.state = ckpt["rng"]["warmup"]
        self.generator.set_state(ckpt["rng"]["torch"])
        self.pool.set_rng_states(ckpt["env_rng"])
        self.evals = list(ckpt["evals"])
        self._aggregate = d["aggregate"]
        self.data.load(self.run_dir / "checkpoints" / d["aggregate"])
        drop_rows_after(self.run_dir / "metrics.jsonl", self.env_steps)
        print(f"resumed {self.run_dir} after iteration {self.iteration} ({self.data.num_episodes} episodes)")

    # ------------------------------------------------------------------ collection
    def collect(self, beta: float) -> dict[str, float]:
        """Roll out ``episodes_per_iteration`` mixture episodes (rounded up to ``num_envs``) and aggregate them."""
        k = self.cfg.num_envs
        drove, success = [], []
        self._new_slots = []
        for _ in range(math.ceil(self.cfg.episodes_per_iteration / k)):
            teacher_drives = self.mix_rng.random(k) < beta
            success.extend(self._collect_episode(teacher_drives).tolist())
            drove.extend(teacher_drives.tolist())
        drove_a, success_a = np.asarray(drove, bool), np.asarray(success, float)
        out = {"rollout/success_rate": float(success_a.mean()), "distill/teacher_episodes": float(drove_a.sum())}
        if (~drove_a).any():
            out["rollout/student_success_rate"] = float(success_a[~drove_a].mean())
        if self.updates > 0:  # the student's error on episodes it has not trained on yet (held out)
            out["losses/distill_new_episodes"] = episode_error(self.policy, self.data, self._new_slots)
        return out

    def _collect_episode(self, teacher_drives: np.ndarray) -> np.ndarray:
        """One episode in each env: the teacher or the student drives (per env), the teacher labels every step."""
        k, steps = self.cfg.num_envs, self.task.max_episode_steps
        buf = EpisodeBuffer(self.obs_spec, k, steps)
        labels = np.zeros((k, steps, self.obs_spec.action_dim), dtype=np.float32)
        obs, _ = self.pool.reset()
        buf.start(obs)
        self.teacher.reset(k)
        hidden = self.policy.initial_hidden(k)
        first = np.ones(k, dtype=bool)
        info: dict[str, Any] = {}
        for t in range(steps):
            label = np.clip(np.asarray(self.teacher.act(obs, first), dtype=np.float32), -1.0, 1.0)
            action = label
            if not teacher_drives.all():
                student, hidden = self.policy.act(obs, hidden, first, explore=False)
                action = np.where(teacher_drives[:, None], label, student).astype(np.float32)
            # the student's memory carries the executed action, as at deployment
            hidden = hidden._replace(prev_action=torch.as_tensor(action, device=self.device))
            if hasattr(self.teacher, "executed"):  # a scripted teacher's memory follows what ran, too
                self.teacher.executed(action)
            labels[:, t] = label
            obs, reward, done, info = self.pool.step(action)
            buf.add(action, reward, obs)
            first[:] = False
            self.env_steps += k
            if done.all():
                break
        for i, ep in enumerate(buf.episodes()):
            ep.pop("reward")
            self._new_slots.append(self.data.add(ep, labels[i, : buf.t]))
            # the goal normaliser sees achieved goals too, as the RL learner's does: it also scales the
            # auxiliary loss's target (the block's position), which desired goals alone may not span
            # (a module student's percept normaliser sees the module's estimates)
            self.policy.update_normalizers({k: ep["obs"][k] for k in (PROPRIO, DESIRED_GOAL, ACHIEVED_GOAL, PERCEPT)
                                            if k in ep["obs"]})
        self.episodes += k
        return np.asarray(info["is_success"], dtype=float)

    # ------------------------------------------------------------------ training
    def train_student(self) -> dict[str, float]:
        """``updates_per_iteration`` Adam steps on windows of the aggregate; the mean loss."""
        cfg, rows = self.cfg, []
        for _ in range(cfg.updates_per_iteration):
            sample, labels = self.data.sample(cfg.batch_size, cfg.seq_len, self.rng, burn_in=cfg.burn_in)
            terms: dict[str, float] = {}
            loss = student_loss(self.policy, sample, labels, self.aux_head, cfg.agent.aux_weight, terms)
            check_finite("losses/distill", loss)
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.agent.grad_clip_norm is not None:
                nn.utils.clip_grad_norm_(self.params, cfg.agent.grad_clip_norm)
            self.opt.step()
            self.policy.soft_update_target(cfg.agent.tau)
            self.updates += 1
            rows.append(terms)
        return {key: float(np.mean([r[key] for r in rows])) for key in rows[0]} if rows else {}

    def evaluate(self) -> dict[str, Any]:
        """Success and final distance of the student on each of ``eval_splits`` (as ``train`` evaluates)."""
        out = evaluate_splits(self.agent, self.train_cfg, self.perception)
        self.evals.append({"env_steps": self.env_steps, **out})
        return out

    # ------------------------------------------------------------------ checkpoints and the loop
    def _payload(self) -> dict[str, Any]:
        """A training checkpoint (``robo_asym.train.loop.Trainer``'s keys) plus the ``distill`` entry."""
        return {
            "version": robo_asym.__version__, "config": self.train_cfg.to_dict(), "task": self.cfg.task,
            "obs_spec": self.obs_spec.to_dict(), "agent": self.agent.state_dict(), "env_steps": self.env_steps,
            "episodes": self.episodes, "pending_updates": 0.0, "recent_success": [],
            "rng": {"replay": self.rng.bit_generator.state, "warmup": self.mix_rng.bit_generator.state,
                    "torch": self.generator.get_state()},
            "env_rng": self.pool.rng_states(), "has_replay": False, "replay_file": None, "evals": self.evals,
            **({"percept_module_sha256": self.perception.sha256} if self.perception is not None else {}),
            "distill": {"config": self.cfg.to_dict(), "teacher": self.teacher_name, "iteration": self.iteration,
                        "updates": self.updates, "student_opt": self.opt.state_dict(), "wall_s": self.wall_s(),
                        "aggregate": self._aggregate, "aux": self.aux_head is not None},
        }

    def save(self, name: str = "latest.pt") -> Path:
        """Write ``checkpoints/<name>``; ``latest.pt`` first writes the aggregate (named by the iteration,
        which the checkpoint names; older aggregates go only once the checkpoint is in place)."""
        ckdir = self.run_dir / "checkpoints"
        if name == "latest.pt":
            self._aggregate = f"aggregate-{self.iteration:04d}.npz"
            self.data.save(ckdir / self._aggregate)
        path = save_checkpoint(ckdir / name, self._payload())
        for old in ckdir.glob("aggregate-*.npz"):
            if old.name != self._aggregate:
                old.unlink()
        return path

    def _log(self, t_start: float, row: dict[str, Any]) -> dict[str, Any]:
        m = {"env_steps": self.env_steps, "episodes": self.episodes, "updates": self.updates,
             "iteration": self.iteration, "charts/elapsed_s": time.perf_counter() - t_start, **row}
        self.logger.log(m)
        if self.progress:
            shown = {k: v for k, v in m.items() if isinstance(v, float) and k != "charts/elapsed_s"}
            print(f"iteration {self.iteration}/{self.cfg.iterations}: " + ", ".join(
                f"{k}={v:.3g}" for k, v in shown.items()), flush=True)
        return m

    def run(self) -> dict[str, Any]:
        """All iterations (collect, aggregate, train, evaluate as scheduled, checkpoint), then the final
        evaluation, ``final.pt`` and ``summary.json``; returns the last metrics row with the final evaluation."""
        cfg = self.cfg
        t_start = self.t_start = time.perf_counter()
        row: dict[str, Any] = {}
        try:
            while self.iteration < cfg.iterations:
                beta, strength = cfg.beta(self.iteration), cfg.collect_strength(self.iteration)
                self.pool.set_strength(strength)
                row = {"distill/beta": beta, "distill/strength": strength, **self.collect(beta),
                       **self.train_student()}
                self.iteration += 1
                last = self.iteration == cfg.iterations
                if last or (cfg.eval_every and self.iteration % cfg.eval_every == 0):
                    row.update(self.evaluate())
                self._log(t_start, row)
                self.save("latest.pt")
            summary = {"env_steps": self.env_steps, "episodes": self.episodes, "updates": self.updates,
                       "iterations": self.iteration, "wall_s": self.wall_s(), **row}
            self.save("final.pt")
            atomic_write_json(self.run_dir / "summary.json", {"final": summary, "evals": self.evals})
        finally:
            self.close()
        return summary

    def wall_s(self) -> float:
        """Wall time of the whole distillation so far: earlier sittings (resumes) plus this one."""
        return self.wall_before + (time.perf_counter() - self.t_start if self.t_start is not None else 0.0)

    def close(self) -> None:
        self.logger.close()
        self.pool.close()
        note_run_end()


def distill(cfg: DistillConfig, run_dir: str | Path, **kwargs: Any) -> dict[str, Any]:
    """Build a :class:`Distiller` and run it."""
    return Distiller(cfg, run_dir, **kwargs).run()
