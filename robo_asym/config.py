"""Training configuration: frozen dataclasses with every field documented (tyro reads the
docstrings into ``robo-asym train --help``). Presets live as JSON in ``train/``."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from robo_asym.algorithms.config import ACTOR_WEIGHTS, AgentConfig
from robo_asym.algorithms.kinds import PIXEL_ACTOR_KINDS
from robo_asym.envs.config import EnvConfig
from robo_asym.replay.her import HER_STRATEGIES

PRESET_DIR = Path(__file__).resolve().parents[1] / "train"
DEVICES = ("auto", "cpu", "cuda")


def check_percept_module(agent: AgentConfig, env: EnvConfig) -> None:
    """ValueError for what an actor on a perception module's estimates (TrainConfig.percept_module,
    DistillConfig.percept_module) cannot have; the module's file itself is read by the run."""
    from robo_asym.envs.tasks import get_task

    if agent.actor != "recurrent-percept":
        raise ValueError(f"percept_module replaces a 'recurrent-percept' actor's percept, and actor "
                         f"{agent.actor!r} reads none; use actor recurrent-percept")
    percept_dim = get_task(env.task).obs_spec_for_mode("percept", env.image_size).percept_dim
    if percept_dim != 3:
        raise ValueError(f"percept_module estimates the block's position (3 values), and task {env.task!r} "
                         f"has a percept of {percept_dim}; valid tasks: push, pick_and_place")
    errors = {k: getattr(env, k) for k in ("percept_bias_cm", "percept_noise_cm") if getattr(env, k)}
    if errors:
        raise ValueError(f"percept_module brings the module's own errors; drop the synthetic ones ({errors})")
    if env.flicker > 0:
        raise ValueError("percept_module: a module's estimate never goes blank; set flicker 0")


@dataclass(frozen=True)
class TrainConfig:
    """One training run: environment, data collection, replay/HER, schedule, evaluation and output."""

    env: EnvConfig = field(default_factory=EnvConfig)
    """The training world: task, camera, image size, randomisation split and strengths, flicker. Its
    obs_mode is derived from the agent (percept for a percept actor; else pixels unless no network reads
    images). In-run evaluation and
    `robo-asym eval` use the same world, with only the split changed."""
    total_steps: int = 100_000
    """Environment steps to train for (summed over all workers)."""
    num_envs: int = 1
    """Parallel environments. 1 steps in-process; more use gymnasium's AsyncVectorEnv (one process each),
    or Ray actors with collector ray."""
    collector: Literal["local", "ray"] = "local"
    """local: the envs step in lockstep with the learner (in-process or AsyncVectorEnv; resumes exactly).
    ray: num_envs Ray actors step whole episodes with the actor weights they were last sent, while the
    learner updates in this process (robo_asym.distributed.collector; needs the ray extra; a resume is
    not bit-exact)."""
    broadcast_every: int = 1
    """collector ray: updates between weight broadcasts to the workers (the lag is logged)."""
    seed: int = 0
    """Run seed: every generator (envs, replay sampling, networks, exploration) derives from it."""
    warmup_steps: int = 2_000
    """Steps before learning starts: uniform random actions, or the actor's own (with exploration noise)
    when init_actor loaded one."""
    demo_episodes: int = 0
    """Episodes of the task's scripted expert (robo_asym.experts) put into the replay before warm-up
    (Nair et al. 2018 seed their replay with demonstrations). They are kept for the whole run (never
    overwritten); agent.bc_weight adds Nair et al.'s behaviour-cloning loss on them (0: replay seeding only).
    The expert reads privileged state; the actor still never does. Their steps count as env steps.
    With num_envs K the count is rounded up to a multiple of K (all K envs run the expert together)."""
    demo_noise: float = 0.1
    """Std of Gaussian noise added to the expert's actions (clipped to [-1, 1]), so the demos cover
    more than the expert's own path."""
    demo_fraction: float = 0.0
    """Share of each batch's sequences drawn from the demonstration episodes (Nair et al. 2018 draw
    128 of 1024); the rest is drawn from the whole replay. 0: uniform over all episodes."""
    batch_size: int = 32
    """Sequences per update."""
    seq_len: int = 8
    """Transitions per sampled sequence (the part the losses use)."""
    burn_in: int = 0
    """Extra leading steps per sequence that only warm up recurrent state (no gradient)."""
    updates_per_step: float = 0.25
    """Gradient updates (critic) per environment step; the actor updates every policy_delay of them."""
    critic_warmup_updates: int = 0
    """The run's first N updates train the critic alone: the actor and its target stay at the weights the
    run starts from, and the normalisers of the actor's inputs as loaded (only the privileged state's learns),
    while the target critic keeps its schedule. For fine-tuning (needs init_actor): a fresh
    critic's gradient otherwise pulls a good actor off its behaviour before the critic knows its value
    (without it a distilled pick student read 0.05 on train after 5,000 updates, where the frozen one read
    0.65). Counted in learner updates, so a resumed run continues the warm-up where it stopped. 0: the actor
    learns from the start."""
    replay_capacity: int = 200_000
    """Replay size in environment steps (whole episodes; images stored once, uint8)."""
    her_strategy: str = "future"
    """Hindsight relabelling: future, final, episode or none."""
    her_k: int = 4
    """HER relabelled goals per real goal: a fraction k/(k+1) of sequences is relabelled."""
    eval_every: int = 5_000
    """Evaluate every N environment steps (0: only at the end)."""
    eval_episodes: int = 10
    """Episodes per split and evaluation."""
    eval_splits: tuple[str, ...] = ("train", "heldout")
    """Randomisation splits to evaluate on."""
    eval_weights: str = "online"
    """Actor weights that evaluation, recordings and (by default) `eval` and `export` use: online (the
    trained actor) or target (its Polyak average with rate agent.tau, smoother than the last update;
    the pixel presets use it)."""
    log_every: int = 1_000
    """Write a metrics line every N environment steps."""
    time_limit_minutes: float = 0.0
    """Stop at the first episode boundary after this much wall-clock time (0: no limit). The run then
    ends as if total_steps were reached (final evaluation, final.pt) and summary.json says so. The
    clock restarts with each --resume, which may also set a new limit."""
    checkpoint_every: int = 10_000
    """Write checkpoints/latest.pt every N environment steps (at episode boundaries)."""
    save_replay: bool = False
    """Also save the replay buffer with each checkpoint, so --resume continues exactly."""
    rerun_every: int = 0
    """Every N training episodes, record one evaluation episode (train split) to RUN_DIR/recordings/ (0: off)."""
    device: str = "auto"
    """auto (CUDA when available, else CPU), cpu or cuda."""
    torch_threads: int = 0
    """torch intra-op threads (0: torch's default, which follows OMP_NUM_THREADS, capped at the CPUs
    this process may use: Ray's reservation inside a Ray worker). Beside other busy jobs, 1 (train
    warns when the load average says the cores are busy)."""
    init_actor: str = ""
    """A run directory or checkpoint (a distilled student, or another train run) whose actor starts this
    run: its evaluated weights (its eval_weights) become the actor and the target actor, with its
    normalisers; the critic starts fresh. "Distill, then fine-tune with the asymmetric critic". The
    task, the observation shapes and the actor's architecture must match (refused, naming what
    differs, before any env starts). Read once, at the start; a resumed run continues from its own
    checkpoint. Empty: the actor starts from the seeded initialisation."""
    init_encoder: str = ""
    """A saved image encoder (``eval/perception_probe.py --save-encoder FILE``: trained to read the block's
    position off randomised frames), or a composed policy (``robo-asym export --perception``, such as
    assets/policies/pick-pixels.pt) whose perception module's encoder is taken, that starts the actor's
    encoder and its target's; the actor's memory
    and heads, and the critic, start from the seeded initialisation (a history critic with
    agent.critic_share_actor_encoder reads the actor's, so the loaded, encoder). Its architecture must equal the
    actor's (refused, naming what differs, before any env starts). An image actor only, and not with
    init_actor (whose actor brings its own encoder). Read once, at the start. Empty: a random encoder."""
    percept_module: str = ""
    """A frozen perception module (an encoder file from ``eval/perception_probe.py --save-encoder``, or a
    composed policy such as assets/policies/push-pixels.pt) whose estimate of the block's position is the
    ``recurrent-percept`` actor's percept, in place of the simulator's: the envs render the camera image,
    the module reads it with the gripper's position, and the actor (and a history critic) sees only that
    estimate, so the controller learns with the module's own errors in the loop. The replay stores the
    estimates, not the images. In-run evaluation, ``robo-asym eval RUN`` and ``robo-asym export RUN`` use
    the module the same way (export writes the composed pixel policy). The module's task, camera, field of
    view, image kind and image size must be the run's; its file is hashed, and a resume, eval or export refuses a
    changed file. Not with percept_bias_cm / percept_noise_cm (the module brings its own errors), flicker or the ray
    collector. Empty: the simulator's percept."""
    agent: AgentConfig = field(default_factory=AgentConfig)
    """Agent hyper-parameters and kinds (actor, critic, algo)."""

    def __post_init__(self) -> None:
        if not isinstance(self.env, EnvConfig):
            raise ValueError(f"env must be an EnvConfig, got {type(self.env).__name__}")
        if self.agent.uses_percept_actor:
            from robo_asym.envs.tasks import get_task

            if not get_task(self.env.task).has_object:
                raise ValueError(f"actor {self.agent.actor!r} reads the block's percept, and task {self.env.task!r} "
                                 "has no object; choose push, pick_and_place or peek_push, or a pixel actor")
        if self.init_encoder:
            if self.init_actor:
                raise ValueError("init_encoder and init_actor both start the actor's encoder (init_actor's run brings "
                                 "its own); give one of them")
            if not self.agent.uses_pixel_actor:
                raise ValueError(f"init_encoder starts an image actor's encoder, and actor {self.agent.actor!r} has "
                                 f"none; valid actors: {list(PIXEL_ACTOR_KINDS)}")
        if self.agent.freeze_encoder and not (self.init_encoder or self.init_actor):
            raise ValueError("agent.freeze_encoder keeps the actor's CNN at the weights it starts from, and this run's "
                             "start is random; give init_encoder (a saved encoder) or init_actor (a run), or leave "
                             "freeze_encoder off")
        if isinstance(self.critic_warmup_updates, int) and self.critic_warmup_updates > 0 and not self.init_actor:
            raise ValueError(f"critic_warmup_updates={self.critic_warmup_updates} keeps the actor at the weights it "
                             "starts from, and this run's actor starts random; give init_actor (a run to fine-tune), "
                             "or set it to 0")
        if self.env.obs_mode != self.obs_mode:
            object.__setattr__(self, "env", self.env.replace(obs_mode=self.obs_mode))
        self.env.check_percept_error(f"actor {self.agent.actor!r}")
        if self.percept_module:
            self._check_percept_module()
        self._check_counts()
        self._check_choices()
        self._check_rates()
        self.agent.check_view_camera(self.env.camera, self.env.camera_fovy)
        self.agent.check_image_kind(self.env.image_kind)
        object.__setattr__(self, "eval_splits", tuple(self.eval_splits))

    def _check_percept_module(self) -> None:
        """What a run on a perception module's estimates cannot have (the file itself is read by the trainer)."""
        check_percept_module(self.agent, self.env)
        if self.collector != "local":
            raise ValueError("percept_module runs its module beside the learner; use collector local, not "
                             f"{self.collector!r}")

    def _check_counts(self) -> None:
        def whole(name: str, minimum: int) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
                raise ValueError(f"{name} must be a whole number >= {minimum}, got {v!r}")

        for name in ("total_steps", "num_envs", "batch_size", "seq_len", "replay_capacity", "eval_episodes",
                     "broadcast_every"):
            whole(name, 1)
        for name in ("warmup_steps", "demo_episodes", "burn_in", "her_k", "eval_every", "log_every", "checkpoint_every",
                     "torch_threads", "rerun_every", "critic_warmup_updates"):
            whole(name, 0)
        from robo_asym.envs.tasks import get_task

        steps = get_task(self.env.task).max_episode_steps
        if self.seq_len + self.burn_in > steps:
            raise ValueError(f"seq_len + burn_in must fit a {steps}-step {self.env.task} episode, "
                             f"got {self.seq_len + self.burn_in}")

    def _check_choices(self) -> None:
        from robo_asym.randomisation import available_splits

        splits = available_splits()
        for s in self.eval_splits:
            if s not in splits:
                raise ValueError(f"unknown randomisation split {s!r}; valid: {splits}")
        for name, valid in (("her_strategy", HER_STRATEGIES), ("eval_weights", ACTOR_WEIGHTS), ("device", DEVICES),
                            ("collector", ("local", "ray"))):
            if getattr(self, name) not in valid:
                raise ValueError(f"unknown {name} {getattr(self, name)!r}; valid: {list(valid)}")

    def _check_rates(self) -> None:
        if not (math.isfinite(self.updates_per_step) and self.updates_per_step > 0):
            raise ValueError(f"updates_per_step must be > 0, got {self.updates_per_step}")
        if not (math.isfinite(self.time_limit_minutes) and self.time_limit_minutes >= 0):
            raise ValueError(f"time_limit_minutes must be >= 0 (0: no limit), got {self.time_limit_minutes}")
        if not (math.isfinite(self.demo_noise) and self.demo_noise >= 0):
            raise ValueError(f"demo_noise must be >= 0, got {self.demo_noise}")
        if not (math.isfinite(self.demo_fraction) and 0.0 <= self.demo_fraction <= 1.0):
            raise ValueError(f"demo_fraction must be in [0, 1], got {self.demo_fraction}")
        if self.demo_episodes == 0 and (self.demo_fraction > 0 or self.agent.bc_weight > 0):
            raise ValueError(
                f"demo_fraction={self.demo_fraction} and agent.bc_weight={self.agent.bc_weight} need demonstrations; "
                "set demo_episodes > 0 (or both to 0)"
            )

    @property
    def obs_mode(self) -> str:
        """percept for a percept actor (its history critic reads percept too); else pixels unless no network
        needs images (oracle actor with the state critic)."""
        a = self.agent
        return "percept" if a.uses_percept_actor else "pixels" if a.reads_images else "state"

    @property
    def task(self) -> str:
        return self.env.task

    def eval_env(self, split: Any) -> EnvConfig:
        """The training world with another randomisation split (what evaluation on ``split`` runs in)."""
        return self.env.replace(randomization=split)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON that describes the run whole: the training split is stored as its full spec (so a
        run on a user's split, or on a shipped split that later changed, resumes and evaluates in the
        world it trained in), and ``eval_split_specs`` holds the specs of the evaluation splits."""
        from robo_asym.randomisation import get_split

        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["eval_splits"] = list(self.eval_splits)
        d["eval_split_specs"] = {name: get_split(name).to_dict() for name in self.eval_splits}
        d["env"] = self.env.replace(randomization=self.env.split).to_dict()
        d["agent"] = self.agent.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrainConfig:
        """Inverse of :meth:`to_dict`. An evaluation split that this process does not know (a user's
        split saved with the run) is registered from ``eval_split_specs``; a known name keeps its
        registered meaning."""
        from robo_asym.randomisation import available_splits, register_split

        d = dict(d)
        for name, spec in d.pop("eval_split_specs", {}).items():
            if name not in available_splits():
                register_split(name, spec)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown TrainConfig field(s) {sorted(unknown)}; valid: {sorted(names)}")
        agent = d.pop("agent", {})
        if not isinstance(agent, AgentConfig):
            agent = AgentConfig.from_dict(agent)
        env = d.pop("env", {})
        if not isinstance(env, EnvConfig):
            env = EnvConfig.from_dict(env)
        if "eval_splits" in d:
            d["eval_splits"] = tuple(d["eval_splits"])
        return cls(agent=agent, env=env, **d)


def available_presets() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.json"))


def load_preset(name: str) -> TrainConfig:
    """A preset from ``train/NAME.json``: a partial TrainConfig dict (with an optional ``agent`` dict)."""
    names = available_presets()
    if name not in names:
        raise ValueError(f"unknown preset {name!r}; valid: {names}")
    raw = json.loads((PRESET_DIR / f"{name}.json").read_text())
    raw.pop("_doc", None)
    return TrainConfig.from_dict(raw)
