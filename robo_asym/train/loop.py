"""The one training loop for every actor/critic/algo variant.

Owns stepping, replay, HER, the update schedule, evaluation, checkpoints and metrics; the agent
(:class:`robo_asym.algorithms.td3.AsymmetricAgent`) owns only networks and update rules.

Update schedule: after ``warmup_steps`` random steps (steps of the loaded actor, with its exploration
noise, when ``init_actor`` starts the run: uniform actions would fill the critic's first data with states a
trained actor never visits), ``updates_per_step`` gradient updates per
env step (fractions accumulate), each on ``batch_size`` sequences of ``seq_len`` transitions
(+ ``burn_in``); the actor and targets update on every ``policy_delay``-th one (TD3), except during
the first ``critic_warmup_updates``, which train the critic (and its target) alone. With the
``state`` critic a critic-only update touches no image gradient, which is what makes pixel
training fit a CPU budget: on 2 cores the CNN's backward pass, not simulation, bounds the run.

Demonstrations: with ``demo_episodes > 0`` the first episodes are driven by the task's scripted
expert (plus ``demo_noise``) and go into the replay like any other episode (HER relabels them
too). Their steps count as env steps and towards ``warmup_steps``. They are never overwritten;
``demo_fraction`` draws a fixed share of every batch from them and ``agent.bc_weight`` adds the
behaviour-cloning loss (Nair et al. 2018). A run resumed without a saved replay has lost its
demonstrations: it then samples uniformly (a warning says so).

Resume: checkpoints are written at episode boundaries with every generator's state (envs,
replay sampling, the agent's torch generator); with ``save_replay`` the replay is saved too and a
resumed run reproduces the uninterrupted one. Without it the replay restarts empty (learning
pauses until ``batch_size`` episodes are back). Ctrl-C finishes the episode in flight and
checkpoints at its end, so a run resumed from it is exact too (with ``save_replay``); a second
Ctrl-C stops at once and keeps the last checkpoint.

Devices: on CUDA, cuDNN picks its convolution algorithms (and runs float32 convolutions in TF32
on Ampere and newer) without deterministic settings, so a CUDA run, or one resumed on another
device (``--resume RUN --device cpu``), is reproducible only up to rounding, not bit for bit.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import shutil
import signal
import sys
import threading
import time
import warnings
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

import robo_asym
from robo_asym.algorithms.td3 import AsymmetricAgent, NonFiniteLossError
from robo_asym.config import TrainConfig
from robo_asym.envs.tasks import get_task
from robo_asym.evaluation import AgentPolicy, ExpertPolicy, evaluate
from robo_asym.evaluation.core import RATE_EVENTS, ModulePerceptPolicy, module_q_fn
from robo_asym.io import atomic_write_json, atomic_write_text, git_revision, machine_info
from robo_asym.logging import ProgressLine, make_logger
from robo_asym.malloc import keep_freed_memory
from robo_asym.networks import native_bfloat16
from robo_asym.replay import EpisodeReplay, relabel
from robo_asym.rewards import sparse_goal_reward
from robo_asym.train.checkpoint import SCHEMA_VERSION, load_checkpoint, save_checkpoint
from robo_asym.train.collect import EnvPool, EpisodeBuffer, ModulePerceptPool


class InexactResumeWarning(UserWarning):
    """A resumed run will not reproduce the uninterrupted one (its saved replay is missing)."""


class TrainingStopped(RuntimeError):
    """Raised (after saving what can be saved) when a run stops early: Ctrl-C or a non-finite loss."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def available_memory_bytes() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but CUDA is not available; use --device cpu or auto")
    return torch.device(name)


def check_encoder_precision(precision: str, device: torch.device) -> None:
    """Refuse bfloat16 conv stacks on a device that would only emulate them (before any work)."""
    if precision == "bfloat16" and native_bfloat16(device) is False:
        if device.type == "cpu":
            here = f" (CPU capability {torch.backends.cpu.get_cpu_capability()})"
            lacks = "AVX512-BF16 or AMX"
        else:
            here, lacks = "", "compute capability 8.0 or newer"
        raise ValueError(
            f"encoder_precision 'bfloat16' needs native bfloat16 on {device.type}{here}: this one lacks "
            f"{lacks} and would emulate it, about 10x slower than float32; use --encoder-precision "
            "float32 (valid: float32, bfloat16)"
        )


def prepare_compute(cfg: TrainConfig, run_dir: Path, *, resume: bool, overwrite: bool,
                    command: str = "train") -> torch.device:
    """The run's device (refusing emulated bfloat16), a fresh run directory unless resuming, torch threads,
    and glibc's allocator set to reuse freed activation memory (:mod:`robo_asym.malloc`). Warnings name
    ``robo-asym COMMAND``."""
    keep_freed_memory()
    device = resolve_device(cfg.device)
    check_encoder_precision(cfg.agent.encoder_precision, device)
    if not resume:
        prepare_run_dir(run_dir, overwrite)
    # 0: torch's own default (which follows OMP_NUM_THREADS), capped at the CPUs this process may use
    threads = cfg.torch_threads or min(torch.get_num_threads(), usable_cpus())
    torch.set_num_threads(threads)
    warning = busy_cores_warning(threads)
    if warning:
        print(f"robo-asym {command}: warning: {warning}", file=sys.stderr)
    note_run_start()
    return device


def usable_cpus() -> int:
    """The CPUs this process may run on: inside a Ray task or actor (a sweep trial), the CPUs Ray
    reserved for it; else its affinity mask (os.cpu_count() where there is none)."""
    ray = sys.modules.get("ray")
    if ray is not None and ray.is_initialized():
        try:
            ctx = ray.get_runtime_context()
            if ctx.worker.mode == ray.WORKER_MODE:
                return max(1, int(ctx.get_assigned_resources().get("CPU", 1)))
        except Exception:  # noqa: BLE001  (not inside a worker: fall through)
            pass
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


#: This process's own runs (train, distill): when the last one ended (time.monotonic()), how long it ran, the
#: CPUs it kept busy on average (its env workers included) and its share of the 1-minute load average when it
#: ended. A serial sweep's next trial subtracts what is left of that share, which the load average would
#: otherwise report as other work.
_OWN_RUNS: dict[str, float] = {}

#: The kernel's 1-minute load average: an exponential average with this time constant (s).
_LOAD_TAU_S = 60.0


def _cpu_seconds() -> float:
    """CPU time of this process and of its finished children (the env workers a run closed)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def note_run_start() -> None:
    _OWN_RUNS.update(start=time.monotonic(), cpu_start=_cpu_seconds(), prior=own_recent_load())


def note_run_end() -> None:
    """Called when a run closes. The load average ramps towards a run's busy CPUs with a 60 s time constant,
    so a run of D seconds adds busy * (1 - exp(-D/60)) to what the earlier runs left, itself decayed."""
    start, cpu_start, prior = (_OWN_RUNS.pop(k, None) for k in ("start", "cpu_start", "prior"))
    if start is None or cpu_start is None:
        return
    now = time.monotonic()
    duration = now - start
    if duration <= 0:
        return
    busy = (_cpu_seconds() - cpu_start) / duration
    kept = math.exp(-duration / _LOAD_TAU_S)
    _OWN_RUNS.update(end=now, duration=duration, busy=busy, load=(prior or 0.0) * kept + busy * (1.0 - kept))


def own_recent_load(now: float | None = None) -> float:
    """What this process's earlier runs still add to the 1-minute load average: their share when the last
    ended, decayed with the kernel's 60 s time constant since (0 when this process has run nothing)."""
    if "end" not in _OWN_RUNS:
        return 0.0
    elapsed = max(0.0, (time.monotonic() if now is None else now) - _OWN_RUNS["end"])
    return _OWN_RUNS["load"] * math.exp(-elapsed / _LOAD_TAU_S)


def busy_cores_warning(threads: int, load: float | None = None, cpus: int | None = None,
                       own: float | None = None) -> str | None:
    """One line when the 1-minute load average says other work already uses half the CPUs or more:
    torch's intra-op threads then compete with it (measured in eval/RESULTS.md), else None. ``own``
    (default :func:`own_recent_load`) is this process's previous run's share of ``load``, not other work."""
    if load is None:
        try:
            load = os.getloadavg()[0]
        except OSError:
            return None
    own = own_recent_load() if own is None else own
    cpus = usable_cpus() if cpus is None else cpus
    if load - own < 0.5 * cpus:
        return None
    mine = f", about {own:.1f} of it this process's previous run" if own >= 0.05 else ""
    return (f"the cores are busy (1-minute load average {load:.1f} on {cpus} CPUs{mine}); this run's {threads} torch "
            f"thread(s) will compete with that work and both slow down far more than sharing explains. Train "
            "alone, or pass --torch-threads 1 beside other jobs")


def _derive_seeds(seed: int) -> dict[str, int]:
    children = np.random.SeedSequence(seed).spawn(4)
    names = ("envs", "replay", "torch", "warmup")
    return {n: int(c.generate_state(1, dtype=np.uint32)[0]) for n, c in zip(names, children)}


def check_run_dir(run_dir: Path, overwrite: bool) -> None:
    """Refuse a non-empty ``run_dir`` unless ``overwrite`` (checked before anything else is said or done)."""
    if run_dir.exists() and any(run_dir.iterdir()) and not overwrite:
        raise ValueError(
            f"run directory {run_dir} already exists and is not empty; pass --resume to continue it, "
            "--overwrite to replace it, or choose another --out"
        )


def prepare_run_dir(run_dir: Path, overwrite: bool) -> None:
    check_run_dir(run_dir, overwrite)
    if run_dir.exists() and any(run_dir.iterdir()):
        shutil.rmtree(run_dir)
    (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)


def _next_multiple(steps: int, every: int) -> float:
    """The first multiple of ``every`` after ``steps`` (infinity when ``every`` is 0: never)."""
    return (steps // every + 1) * every if every else math.inf


def check_replay_memory(cfg: TrainConfig, obs_spec: Any, max_steps: int) -> int:
    """The replay's size in bytes; refuses one that would not fit in the available memory."""
    need = EpisodeReplay.bytes_needed(obs_spec, cfg.replay_capacity, max_steps)
    avail = available_memory_bytes()
    print(f"replay: {cfg.replay_capacity} steps, {need / 2**30:.2f} GiB"
          + (f" (available: {avail / 2**30:.1f} GiB)" if avail else ""))
    if avail is not None and need > 0.8 * avail:
        raise ValueError(
            f"the replay would take {need / 2**30:.1f} GiB but only {avail / 2**30:.1f} GiB is available; "
            f"lower --replay-capacity (each 84x84 step costs ~{max(1, need // cfg.replay_capacity) // 1024} KiB)"
        )
    return need


def eval_setup(agent: Any, cfg: TrainConfig, split: Any, weights: str | None = None,
               perception: Any | None = None) -> tuple[Any, Any]:
    """(policy, EnvConfig) of an evaluation on ``split``: ``agent``'s ``weights`` actor (default
    ``cfg.eval_weights``) in the training world with that split. With ``perception`` (the loaded
    ``cfg.percept_module``) the world renders the camera and the module's estimate is the actor's percept,
    as in training."""
    policy, env = AgentPolicy(agent, weights or cfg.eval_weights), cfg.eval_env(split)
    if perception is None:
        return policy, env
    return ModulePerceptPolicy(policy, perception), env.replace(obs_mode="pixels")


def evaluate_splits(agent: Any, cfg: TrainConfig, perception: Any | None = None) -> dict[str, float]:
    """The in-run evaluation: ``cfg.eval_episodes`` episodes of ``agent``'s ``cfg.eval_weights`` actor on
    each of ``cfg.eval_splits`` (the training world with that split; :func:`eval_setup`), seeds from
    10,000,000 + the run seed. Returns ``eval/<split>/success_rate`` and ``eval/<split>/mean_final_distance``
    (peek_push: also ``eval/<split>/peeked_rate`` and ``eval/<split>/decoy_rate``)."""
    out: dict[str, float] = {}
    for split in cfg.eval_splits:
        policy, env = eval_setup(agent, cfg, split, perception=perception)
        res = evaluate(policy, env, episodes=cfg.eval_episodes, seed=10_000_000 + cfg.seed)
        for key in ("success_rate", "mean_final_distance", *(f"{e}_rate" for e in RATE_EVENTS)):
            if key in res:
                out[f"eval/{split}/{key}"] = res[key]
    return out


def _resumed_config(ckpt: dict[str, Any], total_steps: int | None, time_limit_minutes: float | None,
                    device: str | None) -> TrainConfig:
    """The saved run's config; on resume only when the run stops and where it computes may change (a
    run started on a GPU can go on on a CPU; the numbers then differ in rounding only)."""
    saved = TrainConfig.from_dict(ckpt["config"])
    return dataclasses.replace(
        saved, total_steps=total_steps or saved.total_steps,
        time_limit_minutes=saved.time_limit_minutes if time_limit_minutes is None else time_limit_minutes,
        device=saved.device if device is None else device,
    )


def read_init_encoder(cfg: TrainConfig, obs_spec: Any, command: str = "train") -> dict[str, Any]:
    """``cfg.init_encoder``'s saved encoder, checked to fit this run's actor (TrainConfig.init_encoder);
    ValueError naming the problem when it cannot be read or does not fit. The file is an encoder file, or a
    composed policy (``robo-asym export --perception``), whose perception module's encoder is taken. A file
    trained on another task, camera view or image size is allowed (its weights fit), and said (on stderr, as
    ``robo-asym COMMAND``)."""
    from robo_asym.deploy.policy import is_policy_file
    from robo_asym.networks.pretrained import arch_differences, encoder_payload, read_encoder

    if is_policy_file(cfg.init_encoder):
        from robo_asym.deploy.export import perception_from_policy

        parts = perception_from_policy(cfg.init_encoder)  # refuses a policy without a perception module
        saved = encoder_payload(parts.encoder, {"task": parts.task, **parts.view})
    else:
        saved = read_encoder(cfg.init_encoder)
    a = cfg.agent
    mine = {"image_shape": list(obs_spec.image_shape), "channels": a.encoder_channels,
            "strides": list(a.encoder_strides), "feature_dim": a.feature_dim, "head": a.encoder_head}
    differ = arch_differences(mine, saved)
    if differ:
        raise ValueError(f"--init-encoder {cfg.init_encoder} does not fit this run's actor encoder (this run vs "
                         f"file): {'; '.join(differ)}")
    meta = saved.get("meta", {})
    kind = meta.get("image_kind", "rgb")  # files from before depth cameras read colour
    if kind != cfg.env.image_kind:
        raise ValueError(f"--init-encoder {cfg.init_encoder} reads {kind} images and this run's camera gives "
                         f"{cfg.env.image_kind} (--image-kind): its weights would read one as the other")
    seen = {"task": cfg.task, "camera": cfg.env.camera, "camera_fovy": cfg.env.camera_fovy}
    other = [f"{k}: {v!r} vs {meta.get(k)!r}" for k, v in seen.items() if k in meta and meta[k] != v]
    if other:
        print(f"robo-asym {command}: warning: --init-encoder {cfg.init_encoder} was trained on other frames (this run "
              f"vs it): {'; '.join(other)}", file=sys.stderr)
    return saved


def read_init_actor(cfg: TrainConfig, obs_spec: Any) -> tuple[dict[str, Any], str, str]:
    """``cfg.init_actor``'s (agent state, evaluated weights, checkpoint path), checked to fit this run's
    actor (TrainConfig.init_actor); ValueError naming the problem when it cannot be read or does not fit."""
    from robo_asym.algorithms.policy import actor_mismatch
    from robo_asym.specs import ObsSpec

    try:
        ckpt = load_checkpoint(cfg.init_actor)
    except (OSError, ValueError) as exc:
        raise ValueError(f"--init-actor {cfg.init_actor}: {exc}") from None
    source = TrainConfig.from_dict(ckpt["config"])
    if source.task != cfg.task:
        raise ValueError(f"--init-actor {cfg.init_actor} is a {source.task!r} run and this run is {cfg.task!r}: "
                         "an actor starts only a run of its own task")
    differ = actor_mismatch(cfg.agent, obs_spec, source.agent, ObsSpec.from_dict(ckpt["obs_spec"]))
    if differ:
        raise ValueError(f"--init-actor {cfg.init_actor}: its actor does not fit this run's (this run vs it): "
                         + "; ".join(differ))
    if source.percept_module:  # its actor learnt on that module's estimates: it must go on reading them
        from robo_asym.io import file_sha256

        trained = ckpt.get("percept_module_sha256")
        if not cfg.percept_module or not Path(cfg.percept_module).is_file() or \
                file_sha256(cfg.percept_module) != trained:
            raise ValueError(f"--init-actor {cfg.init_actor} learnt on the estimates of the perception module "
                             f"{source.percept_module}; give this run that same file (--percept-module), so that "
                             "its actor reads what it learnt on" + (f" ({cfg.percept_module} is another file)"
                                                                     if cfg.percept_module else ""))
    if obs_spec.image_shape is not None and source.env.image_kind != cfg.env.image_kind:
        raise ValueError(f"--init-actor {cfg.init_actor} read {source.env.image_kind} images and this run's camera "
                         f"gives {cfg.env.image_kind} (--image-kind): its weights would read one as the other")
    view = [f"{name}: {getattr(cfg.env, name)!r} vs {getattr(source.env, name)!r}" for name in ("camera", "camera_fovy")
            if getattr(cfg.env, name) != getattr(source.env, name)]
    if view:  # the weights fit, but they learnt another view: allowed (fine-tuning to a new camera), and said
        print(f"robo-asym train: warning: --init-actor {cfg.init_actor} was trained with another camera view "
              f"(this run vs it): {'; '.join(view)}", file=sys.stderr)
    return ckpt["agent"], source.eval_weights, str(ckpt.get("path", cfg.init_actor))


class Trainer:
    """Builds everything for one run; :meth:`run` trains to ``cfg.total_steps``."""

    def __init__(self, cfg: TrainConfig | None, run_dir: str | Path, *, resume: bool = False,
                 overwrite: bool = False, progress: bool = True, total_steps: int | None = None,
                 time_limit_minutes: float | None = None, device: str | None = None,
                 ray_address: str | None = None, stop_file: str | Path | None = None) -> None:
        self.run_dir = Path(run_dir)
        self.stop_file = Path(stop_file) if stop_file is not None else None
        self.latest_path = self.run_dir / "checkpoints" / "latest.pt"
        ckpt = load_checkpoint(self.latest_path) if resume else None
        if ckpt is not None:
            cfg = _resumed_config(ckpt, total_steps, time_limit_minutes, device)
        elif cfg is None:
            raise ValueError("a TrainConfig is required unless resuming")
        if not resume:
            check_run_dir(self.run_dir, overwrite)
        self.cfg = cfg
        self.task = get_task(cfg.task)
        obs_spec = self.task.obs_spec_for_mode(cfg.obs_mode, cfg.env.image_size)
        self.perception = None
        if cfg.percept_module:  # read and checked before anything is written; a resume needs the same file
            from robo_asym.deploy.export import run_perception

            if ckpt is None:  # the run keeps the absolute path, so it resumes and evaluates from any folder
                cfg = dataclasses.replace(cfg, percept_module=str(Path(cfg.percept_module).resolve()))
                self.cfg = cfg
            self.perception = run_perception(cfg, ckpt.get("percept_module_sha256", "") if ckpt is not None
                                             else None)
        self.replay_bytes = check_replay_memory(cfg, obs_spec, self.task.max_episode_steps)
        warm = read_init_actor(cfg, obs_spec) if ckpt is None and cfg.init_actor else None
        encoder = read_init_encoder(cfg, obs_spec) if ckpt is None and cfg.init_encoder else None
        self.device = prepare_compute(cfg, self.run_dir, resume=resume, overwrite=overwrite)
        self.seeds = _derive_seeds(cfg.seed)
        self.generator = torch.Generator(device="cpu").manual_seed(self.seeds["torch"])
        self.rng = np.random.default_rng(self.seeds["replay"])
        self.warmup_rng = np.random.default_rng(self.seeds["warmup"])
        self.agent = AsymmetricAgent(cfg.agent, obs_spec, self.device, self.generator)
        if warm is not None:
            self.agent.policy.warm_start(warm[0], warm[1])
            print(f"actor ({warm[1]} weights) and normalisers from {warm[2]}")
        if encoder is not None:
            self.agent.policy.init_encoder(encoder)
            read = encoder.get("meta", {}).get("error_cm", {})
            print(f"actor encoder from {cfg.init_encoder}" + (f" (block error, cm: {read})" if read else ""))
        self.replay = EpisodeReplay(obs_spec, cfg.replay_capacity, self.task.max_episode_steps)
        self.reward_fn = functools.partial(sparse_goal_reward, threshold=self.task.distance_threshold)
        self.obs_spec = obs_spec
        self.pool = self._make_collector(ray_address)
        self.demo_policy = ExpertPolicy(cfg.task)
        self.env_steps = 0
        self.episodes = 0
        self.pending_updates = 0.0
        self.recent_success: deque[float] = deque(maxlen=100)
        self.last_metrics: dict[str, float] = {}
        self.update_seconds = 0.0
        self.evals: list[dict[str, Any]] = []
        self._replay_file: str | None = None  # the replay file of the last checkpoint (save_replay only)
        if ckpt is not None:
            self._restore(ckpt)
        else:
            atomic_write_json(self.run_dir / "config.json", {
                "config": cfg.to_dict(), "seed": cfg.seed, "version": robo_asym.__version__,
                "schema": SCHEMA_VERSION, "revision": git_revision(), "machine": machine_info(),
                "device": str(self.device), "obs_spec": obs_spec.to_dict(),
                **({"percept_module_sha256": self.perception.sha256} if self.perception is not None else {}),
            })
        self.logger = make_logger(self.run_dir)
        self.progress = ProgressLine(cfg.total_steps, every_steps=cfg.log_every) if progress else None

    def _make_collector(self, ray_address: str | None) -> Any:
        """The in-process / AsyncVectorEnv pool, or (collector ray) the Ray workers."""
        cfg = self.cfg
        if cfg.collector == "local":
            if ray_address is not None:
                raise ValueError("--ray-address needs --collector ray")
            if self.perception is not None:
                return ModulePerceptPool(cfg.env, cfg.num_envs, self.seeds["envs"], self.perception)
            return EnvPool(cfg.env, cfg.num_envs, self.seeds["envs"])
        from robo_asym.distributed.collector import RayCollector

        self._remote_mode: str | None = None
        return RayCollector(cfg.env, cfg.num_envs, self.seeds["envs"], cfg.agent.to_dict(), self.obs_spec,
                            broadcast_every=cfg.broadcast_every, demo_noise=cfg.demo_noise, address=ray_address)

    # ------------------------------------------------------------------ checkpoints
    def _payload(self) -> dict[str, Any]:
        return {
            "version": robo_asym.__version__,
            "config": self.cfg.to_dict(),
            "task": self.cfg.task,
            "obs_spec": self.obs_spec.to_dict(),
            "agent": self.agent.state_dict(),
            "env_steps": self.env_steps,
            "episodes": self.episodes,
            "pending_updates": self.pending_updates,
            "recent_success": list(self.recent_success),
            "rng": {
                "replay": self.rng.bit_generator.state,
                "warmup": self.warmup_rng.bit_generator.state,
                "torch": self.generator.get_state(),
            },
            "env_rng": self.pool.rng_states(),
            "has_replay": self.cfg.save_replay,
            "replay_file": self._replay_file,
            "evals": self.evals,
            **({"percept_module_sha256": self.perception.sha256} if self.perception is not None else {}),
        }

    def save(self, name: str = "latest.pt", *, with_replay: bool = True) -> Path:
        """Write ``checkpoints/<name>``; with ``save_replay`` (and ``with_replay``) first the replay.

        The replay goes to a file named by the step count, which the checkpoint names; older
        replay files are deleted only after the checkpoint is in place. A kill at any moment thus
        leaves ``latest.pt`` paired with the replay it was written with.
        """
        ckdir = self.run_dir / "checkpoints"
        with_replay = with_replay and self.cfg.save_replay
        if with_replay:
            self._replay_file = f"replay-{self.env_steps:010d}.npz"
            self.replay.save(ckdir / self._replay_file)
        path = save_checkpoint(ckdir / name, self._payload())
        if with_replay:
            for old in [*ckdir.glob("replay-*.npz"), ckdir / "replay.npz"]:
                if old.name != self._replay_file and old.is_file():
                    old.unlink()
        return path

    def _restore(self, ckpt: dict[str, Any]) -> None:
        """Continue from ``ckpt`` (already migrated to the current schema by ``load_checkpoint``)."""
        self.agent.load_state_dict(ckpt["agent"])
        self.env_steps = int(ckpt["env_steps"])
        self.episodes = int(ckpt["episodes"])
        self.pending_updates = float(ckpt["pending_updates"])
        self.recent_success.extend(ckpt["recent_success"])
        self.rng.bit_generator.state = ckpt["rng"]["replay"]
        self.warmup_rng.bit_generator.state = ckpt["rng"]["warmup"]
        self.generator.set_state(ckpt["rng"]["torch"])
        self.pool.set_rng_states(ckpt["env_rng"])
        self.evals = list(ckpt["evals"])
        drop_rows_after(self.run_dir / "metrics.jsonl", self.env_steps)
        if ckpt.get("has_replay"):
            self._replay_file = ckpt["replay_file"]
            replay_file = self.run_dir / "checkpoints" / self._replay_file
            if replay_file.is_file():
                self.replay.load(replay_file)
            else:
                warnings.warn(f"{replay_file} (the replay this checkpoint was saved with) is missing; "
                              "the replay restarts empty, so this resume is not exact", InexactResumeWarning,
                              stacklevel=2)
                self._replay_file = None
        print(f"resumed {self.run_dir} at {self.env_steps} env steps ({self.replay.num_episodes} episodes in replay)")
        if self.cfg.demo_episodes and self.episodes >= self.cfg.demo_episodes and not self.replay.num_demo_episodes:
            warnings.warn("the replay was not saved (--save-replay), so its demonstrations are gone; batches are "
                          "now drawn uniformly and the BC loss has no demonstration steps", InexactResumeWarning,
                          stacklevel=2)

    # ------------------------------------------------------------------ training
    @property
    def _actor_frozen(self) -> bool:
        """Whether the run is still in its critic warm-up (TrainConfig.critic_warmup_updates)."""
        return self.agent.num_updates < self.cfg.critic_warmup_updates

    def _update(self) -> None:
        cfg = self.cfg
        demo_fraction = cfg.demo_fraction if self.replay.num_demo_episodes else 0.0
        sample = self.replay.sample(cfg.batch_size, cfg.seq_len, self.rng, burn_in=cfg.burn_in,
                                    demo_fraction=demo_fraction)
        batch = relabel(sample, cfg.her_strategy, cfg.her_k, self.rng, self.reward_fn)
        t0 = time.perf_counter()
        update_actor = self.agent.num_updates % self.agent.policy_delay == 0
        self.last_metrics.update(self.agent.update(batch, update_actor=update_actor, actor_frozen=self._actor_frozen))
        self.update_seconds += time.perf_counter() - t0

    def evaluate(self) -> dict[str, Any]:
        """Success and final distance on each of ``eval_splits``, in the training world otherwise."""
        out = evaluate_splits(self.agent, self.cfg, self.perception)
        self.evals.append({"env_steps": self.env_steps, **out})
        return out

    def record_rollout(self) -> Path:
        """One evaluation episode on the training split, recorded for rerun in eval's schema
        (:data:`robo_asym.evaluation.recording.SCHEMA`), labelled with the run, weights, split and steps."""
        from robo_asym.evaluation.recording import RolloutRecorder

        path = self.run_dir / "recordings" / f"episode_{self.episodes:07d}.rrd"
        with RolloutRecorder(path, application_id="robo_asym_train") as rec:
            rec.set_source(run=self.run_dir.name, weights=self.cfg.eval_weights, split=self.cfg.env.split_name,
                           env_steps=str(self.env_steps))
            # the camera image too, unless the actor reads the simulator's percept (which a pixel env does not
            # give); on a perception module's estimates it is the image the module read
            policy, env = eval_setup(self.agent, self.cfg, self.cfg.env.randomization, perception=self.perception)
            mode = "percept" if self.cfg.obs_mode == "percept" and self.perception is None else "pixels"
            q_fn = self.agent.critic_value
            if self.perception is not None:  # the recorded steps hold the image: the module reads them again
                q_fn = module_q_fn(q_fn, self.perception)
            evaluate(policy, env.replace(obs_mode=mode), episodes=1, seed=20_000_000 + self.episodes,
                     recorder=rec, record_episodes=1, q_fn=q_fn)
        return path

    def _log(self, t_start: float, steps_start: int, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        elapsed = time.perf_counter() - t_start
        m: dict[str, Any] = {
            "env_steps": self.env_steps,
            "episodes": self.episodes,
            "updates": self.agent.num_updates,
            "charts/sps": (self.env_steps - steps_start) / max(elapsed, 1e-9),
            "charts/elapsed_s": elapsed,
            "charts/update_s": self.update_seconds,
            "rollout/success_rate": float(np.mean(self.recent_success)) if self.recent_success else float("nan"),
        }
        m.update(self.last_metrics)
        if extra:
            m.update(extra)
        self.logger.log(m)
        return m

    def run(self) -> dict[str, Any]:
        """Train to ``total_steps`` (or the time limit): whole episodes, each followed by its bookkeeping."""
        cfg = self.cfg
        buf = EpisodeBuffer(self.obs_spec, cfg.num_envs, self.task.max_episode_steps)
        clock = _Clock(self.env_steps, self.agent.num_updates, cfg.time_limit_minutes)
        schedule = _Schedule(self.env_steps, cfg)
        stopped_by = "total_steps"
        stop = _StopRequest(self.stop_file)
        try:
            while self.env_steps < cfg.total_steps:
                if clock.expired():
                    stopped_by = "time_limit"
                    print(f"time limit of {cfg.time_limit_minutes} min reached at {self.env_steps} env steps")
                    break
                if cfg.collector == "ray":
                    episodes, info, demo = self._collect_remote(clock)
                else:
                    demo = self.episodes < cfg.demo_episodes
                    info = self._collect_episode(buf, demo, clock)
                    episodes = buf.episodes()
                self._on_episode_end(episodes, demo, info, schedule, clock, stop)
        except NonFiniteLossError as exc:
            self._close()
            raise TrainingStopped(
                f"stopped: {exc.name} became {exc.value} at {self.env_steps} env steps; the last good checkpoint "
                f"is {self.latest_path} (not overwritten)", exit_code=3
            ) from exc
        except TrainingStopped:
            raise
        except KeyboardInterrupt as exc:
            # A second Ctrl-C (or one the handler could not catch): stop now. The state mid-episode or
            # mid-update is not a consistent checkpoint, so the last one written stays.
            self._close()
            kept = (f"the last checkpoint, {self.latest_path}, is kept (resume with --resume {self.run_dir})"
                    if self.latest_path.is_file() else "no checkpoint had been written yet")
            raise TrainingStopped(f"stopped at once at {self.env_steps} env steps; {kept}", exit_code=130) from exc
        except Exception:
            self._close()  # env workers, Ray actors and the Ray session do not outlive a failed run
            raise
        finally:
            stop.restore()
        return self._finish(clock, stopped_by)

    def _collect_episode(self, buf: EpisodeBuffer, demo: bool, clock: _Clock) -> dict[str, Any]:
        """Step all envs through one episode (expert, warm-up or actor actions), updating as scheduled."""
        cfg, K = self.cfg, self.cfg.num_envs
        obs, _ = self.pool.reset()
        buf.start(obs)
        hidden = self.agent.initial_hidden(K)
        first = np.ones(K, dtype=bool)
        if demo:
            self.demo_policy.reset(K)
        info: dict[str, Any] = {}
        for _ in range(self.task.max_episode_steps):
            if demo:
                action = self._demo_actions(obs, first)
            elif self.env_steps < cfg.warmup_steps and not cfg.init_actor:
                action = self.warmup_rng.uniform(-1, 1, size=(K, self.obs_spec.action_dim)).astype(np.float32)
            else:
                action, hidden = self.agent.act(obs, hidden, first, explore=True)
            obs, reward, done, info = self.pool.step(action)
            buf.add(action, reward, obs)
            first[:] = False
            self.env_steps += K
            self._update_for(K)
            if self.progress is not None:
                self.progress.update(self.env_steps, self._progress_fields(clock.start, clock.steps_start))
            if done.all():
                break
        return info

    def _update_for(self, steps: int) -> None:
        """The updates ``steps`` new env steps earn (``updates_per_step`` each), once learning has started."""
        cfg = self.cfg
        if self.env_steps >= cfg.warmup_steps and self.replay.num_episodes >= max(1, math.ceil(cfg.batch_size / 8)):
            self.pending_updates += cfg.updates_per_step * steps
            while self.pending_updates >= 1.0:
                self._update()
                self.pending_updates -= 1.0

    def _launch_remote(self) -> None:
        """Send the Ray workers their next episodes: expert, warm-up or actor, by what was sent so far."""
        cfg, col = self.cfg, self.pool
        if self._remote_mode is None:  # the first round of this sitting
            self._launched = (self.episodes, self.env_steps)
            col.broadcast(cpu_state(self.agent.policy.state_dict()), self.agent.num_updates, force=True)
        episodes, steps = self._launched
        random_warmup = steps < cfg.warmup_steps and not cfg.init_actor  # a loaded actor collects its own warm-up
        mode = "demo" if episodes < cfg.demo_episodes else "warmup" if random_warmup else "actor"
        col.launch(mode)
        self._remote_mode = mode
        self._launched = (episodes + col.num_envs, steps + col.num_envs * self.task.max_episode_steps)

    def _collect_remote(self, clock: _Clock) -> tuple[list[dict[str, Any]], dict[str, Any], bool]:
        """The whole episodes of the round in flight; the next round starts (newest weights when due)
        before this round's updates, so the workers collect while the learner learns."""
        col = self.pool
        if self._remote_mode is None:
            self._launch_remote()
        mode = self._remote_mode
        eps = col.gather()
        if col.last_dropped:  # what the next rounds' modes count: episodes that arrived, not ones sent
            episodes, steps = self._launched
            self._launched = (episodes - col.last_dropped, steps - col.last_dropped * self.task.max_episode_steps)
        col.broadcast(cpu_state(self.agent.policy.state_dict()), self.agent.num_updates)
        self._launch_remote()
        steps = sum(len(e["action"]) for e in eps)
        if eps:
            self.last_metrics["collect/weight_lag_updates"] = float(np.mean(
                [self.agent.num_updates - e["version"] for e in eps]))
        self.last_metrics["collect/workers_replaced"] = float(col.replaced)
        self.env_steps += steps
        self._update_for(steps)
        if self.progress is not None:
            self.progress.update(self.env_steps, self._progress_fields(clock.start, clock.steps_start))
        info = {"is_success": np.array([e["success"] for e in eps], dtype=np.float32)}
        return [{"obs": e["obs"], "action": e["action"]} for e in eps], info, mode == "demo"

    def _on_episode_end(self, episodes: list[dict[str, Any]], demo: bool, info: dict[str, Any], schedule: _Schedule,
                        clock: _Clock, stop: _StopRequest) -> None:
        """Store the episodes, then evaluate, log, record and checkpoint as scheduled; honour a Ctrl-C."""
        cfg, K = self.cfg, self.cfg.num_envs
        frozen = self._actor_frozen  # the actor's inputs keep their normalisation too
        for ep in episodes:
            ep.pop("reward", None)
            self.replay.add_episode(ep, demo=demo)
            self.agent.update_normalizers(ep["obs"], actor_frozen=frozen)
        self.recent_success.extend(info["is_success"].tolist())
        self.episodes += len(episodes)
        extra: dict[str, Any] = {}
        if schedule.due("eval", self.env_steps):
            extra = self.evaluate()
            schedule.done("eval", self.env_steps)
        if schedule.due("log", self.env_steps) or extra:
            self._log(clock.start, clock.steps_start, extra)
            schedule.done("log", self.env_steps)
        if cfg.rerun_every and (self.episodes // K) % max(1, cfg.rerun_every // K) == 0:
            self.record_rollout()
        saved = schedule.due("checkpoint", self.env_steps)
        if saved:
            self.save("latest.pt")
            schedule.done("checkpoint", self.env_steps)
        if stop.requested:
            path = self.latest_path if saved else self.save("latest.pt")
            self._close()
            raise TrainingStopped(f"interrupted at {self.env_steps} env steps (an episode boundary); wrote "
                                  f"{path} (resume with --resume {self.run_dir})", exit_code=130)

    def _finish(self, clock: _Clock, stopped_by: str) -> dict[str, Any]:
        """Final evaluation, ``final.pt`` and ``summary.json``."""
        # The scheduled evaluation may have just run at this very step (total_steps a multiple of
        # eval_every). Evaluation is deterministic in the weights, so reuse it: the curve (evals and
        # metrics.jsonl) lists each step's evaluation once.
        reused = bool(self.evals) and self.evals[-1]["env_steps"] == self.env_steps
        final_eval = {k: v for k, v in self.evals[-1].items() if k != "env_steps"} if reused else self.evaluate()
        summary = self._log(clock.start, clock.steps_start, None if reused else final_eval)
        summary.update(final_eval)
        self.save("latest.pt")
        self.save("final.pt", with_replay=False)  # it names latest.pt's replay file: the same replay
        updates = self.agent.num_updates - clock.updates_start
        summary["throughput/updates_per_s"] = updates / max(self.update_seconds, 1e-9)
        summary["stopped_by"] = stopped_by
        atomic_write_json(self.run_dir / "summary.json", {"final": summary, "evals": self.evals})
        self._close()
        return summary

    def _demo_actions(self, obs: dict[str, np.ndarray], first: np.ndarray) -> np.ndarray:
        """The scripted experts' actions for the K envs, plus ``demo_noise`` Gaussian noise."""
        action = self.demo_policy.act(obs, first)
        if self.cfg.demo_noise > 0:
            action = action + self.cfg.demo_noise * self.warmup_rng.standard_normal(action.shape)
        action = np.clip(action, -1.0, 1.0).astype(np.float32)
        self.demo_policy.executed(action)
        return action

    def _progress_fields(self, t_start: float, steps_start: int) -> dict[str, float]:
        f = {"sps": (self.env_steps - steps_start) / max(time.perf_counter() - t_start, 1e-9)}
        if self.recent_success:
            f["success"] = float(np.mean(self.recent_success))
        for k in ("losses/critic", "losses/actor", "losses/aux", "losses/bc"):
            if k in self.last_metrics:
                f[k.split("/")[1]] = self.last_metrics[k]
        return f

    def _close(self) -> None:
        if self.progress is not None:
            self.progress.close()
        self.logger.close()
        self.pool.close()
        note_run_end()


class _Clock:
    """Where this sitting started (wall clock, env steps, updates) and when its time limit ends."""

    def __init__(self, env_steps: int, updates: int, time_limit_minutes: float) -> None:
        self.start = time.perf_counter()
        self.steps_start = env_steps
        self.updates_start = updates  # update_seconds counts this process only, so must this
        self.deadline = self.start + 60.0 * time_limit_minutes if time_limit_minutes else math.inf

    def expired(self) -> bool:
        return time.perf_counter() >= self.deadline


class _Schedule:
    """The eval / log / checkpoint points: each fires at the first episode boundary at or past a
    multiple of its period (0: never), counted from where the run (or the resumed run) stands."""

    def __init__(self, env_steps: int, cfg: TrainConfig) -> None:
        self.every = {"eval": cfg.eval_every, "log": cfg.log_every, "checkpoint": cfg.checkpoint_every}
        self.next = {k: _next_multiple(env_steps, v) for k, v in self.every.items()}

    def due(self, what: str, env_steps: int) -> bool:
        return env_steps >= self.next[what]

    def done(self, what: str, env_steps: int) -> None:
        self.next[what] = _next_multiple(env_steps, self.every[what])


class _StopRequest:
    """Ctrl-C during :meth:`Trainer.run`: the first SIGINT asks the loop to finish the episode in
    flight and write a checkpoint there (a consistent state, which resumes like any other); the
    second raises ``KeyboardInterrupt`` at once. Installed only in the main thread (the only one
    that receives signals); the env workers ignore SIGINT (``collect.py``).

    ``stop_file``: the same request from outside the process, for a run in a thread or on another
    machine (a sweep's trials on Ray): once that path exists, the loop stops at the next episode
    boundary as after a first Ctrl-C. Checked once per episode."""

    def __init__(self, stop_file: Path | None = None) -> None:
        self._signalled = False
        self._stop_file = stop_file
        self._previous: Any = None
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)

    @property
    def requested(self) -> bool:
        if not self._signalled and self._stop_file is not None and self._stop_file.exists():
            self._signalled = True
            print(f"\n{self._stop_file} exists: stopping at this episode boundary with a checkpoint",
                  file=sys.stderr, flush=True)
        return self._signalled

    def _handle(self, signum: int, frame: Any) -> None:
        if self._signalled:
            raise KeyboardInterrupt
        self._signalled = True
        # os.write, not print: a handler that prints while stderr is being written raises "reentrant call"
        os.write(2, b"\nCtrl-C: finishing this episode, then writing a checkpoint (Ctrl-C again to stop at once)\n")

    def restore(self) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


def train(cfg: TrainConfig, run_dir: str | Path, **kwargs: Any) -> dict[str, Any]:
    return Trainer(cfg, run_dir, **kwargs).run()


def drop_rows_after(path: Path, env_steps: int) -> None:
    """Rewrite ``metrics.jsonl`` without the rows logged after the checkpoint being resumed (a crash
    or kill after the last checkpoint leaves rows that the resumed run will log again)."""
    if not path.is_file():
        return
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    keep = [ln for ln in lines if json.loads(ln).get("env_steps", 0) <= env_steps]
    if len(keep) < len(lines):
        print(f"metrics.jsonl: dropped {len(lines) - len(keep)} row(s) logged after the checkpoint "
              f"at {env_steps} steps")
        atomic_write_text(path, "".join(ln + "\n" for ln in keep))


def cpu_state(state: Any) -> Any:
    """A (nested) state dict with every tensor on the CPU (what Ray workers are sent)."""
    if isinstance(state, torch.Tensor):
        return state.detach().cpu()
    if isinstance(state, Mapping):
        return {k: cpu_state(v) for k, v in state.items()}
    return state


def read_metrics(run_dir: str | Path) -> list[dict[str, Any]]:
    path = Path(run_dir) / "metrics.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
