"""``DistillConfig``: one DAgger distillation run (Ross, Gordon & Bagnell 2011), every field documented.

Validated once, in ``__post_init__``; every check runs before any environment or network exists.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from robo_asym.algorithms.config import ACTOR_WEIGHTS, AgentConfig
from robo_asym.algorithms.kinds import PERCEPT_ACTOR_KINDS, PIXEL_ACTOR_KINDS
from robo_asym.config import check_percept_module
from robo_asym.envs.config import EnvConfig

DEVICES = ("auto", "cpu", "cuda")


#: The student's default auxiliary-loss weight (``agent.aux_weight``; the RL actor's default is 1). The
#: action regression the student minimises is about 100x smaller than the RL actor's loss (0.005-0.04
#: against O(1) Q-values), so at the RL weight the block-position regression would be nearly all of the
#: gradient; at 0.1 the two terms are of one size. Measured on the tiny reach student (20 episodes):
#: weight 0 succeeded 1.00, weight 1 0.95 (its action loss doubled), weight 0.1 0.95 (eval/RESULTS.md).
DISTILL_AUX_WEIGHT = 0.1


def _student_agent() -> AgentConfig:
    return AgentConfig(actor="recurrent", aux_weight=DISTILL_AUX_WEIGHT)


@dataclass(frozen=True)
class DistillConfig:
    """DAgger from a privileged teacher into an image student (the RL actor's exact architecture), or into a
    module student (a recurrent-percept controller on a frozen perception module's estimates; percept_module)."""

    env: EnvConfig = field(default_factory=EnvConfig)
    """The training world: task, camera, image size, randomisation split (--randomization) and strengths.
    obs_mode is pixels (the student reads the camera), or percept with percept_module (the module reads the
    camera and the student its estimate). Evaluation uses it with only the split changed."""
    agent: AgentConfig = field(default_factory=_student_agent)
    """The student's architecture: only the actor fields are read (actor, core, encoder, MLP sizes,
    augment, aug_pad, aug_rotate_deg, aug_zoom, aug_tilt_deg, aug_colour_jitter, random_conv, strong_aug_mode,
    svea_alpha/beta, grad_clip_norm, tau, and aux_weight: the weight of the auxiliary block-position regression on
    the student's image features, DISTILL_AUX_WEIGHT = 0.1 by default and with a preset; 0 turns it off; a
    module student has no image features, so it has no auxiliary loss).
    The actor must be a pixel kind (recurrent or frame-stack), or recurrent-percept with percept_module: the
    student never reads privileged state. critic is set to "state" and bc_weight to 0: the saved agent's critic
    is an untrained stub."""
    iterations: int = 8
    """DAgger iterations i = 0 .. iterations-1: each collects, aggregates, then trains."""
    episodes_per_iteration: int = 8
    """Episodes rolled out by the mixture policy per iteration (rounded up to a multiple of num_envs)."""
    updates_per_iteration: int = 100
    """Gradient steps on the aggregated data after each iteration's collection."""
    batch_size: int = 32
    """Sequences per gradient step."""
    seq_len: int = 8
    """Labelled transitions per sampled sequence (the part the loss uses)."""
    burn_in: int = 0
    """Extra leading steps per sequence that only warm up the recurrent state (no gradient; R2D2)."""
    strength_ramp: int = 0
    """A randomisation curriculum: iteration i collects at strength ``env.strength * min(1, i / strength_ramp)``,
    so iteration 0 runs in the canonical scene and iteration ``strength_ramp`` on the full split
    (0: the full strength from iteration 0). Every group's ranges scale with it (as ``--strength``).
    In-run and final evaluations always use the full strength."""
    beta0: float = 1.0
    """Teacher probability of iteration 0 (DAgger: 1, i.e. iteration 0 is pure behaviour cloning)."""
    beta_decay: float = 0.5
    """beta_i = beta0 * beta_decay**i: the probability that the teacher drives an episode in iteration i."""
    lr: float = 1e-3
    """Adam learning rate of the student."""
    num_envs: int = 1
    """Parallel environments (each draws its own teacher/student choice per episode)."""
    eval_every: int = 1
    """Evaluate on eval_splits every N iterations (0: only at the end)."""
    eval_episodes: int = 10
    """Episodes per split and evaluation."""
    eval_splits: tuple[str, ...] = ("train", "heldout")
    """Randomisation splits to evaluate on."""
    eval_weights: str = "online"
    """Student weights that evaluation (and by default `eval` / `export`) use: online, or target (a Polyak
    average of the online weights with rate agent.tau, updated after every gradient step)."""
    init_encoder: str = ""
    """A saved image encoder (``eval/perception_probe.py --save-encoder FILE``: trained to read the block's
    position off randomised frames), or a composed policy (``robo-asym export --perception``, such as
    assets/policies/pick-pixels.pt) whose perception module's encoder is taken, that starts the student's
    encoder and its target's; the student's memory,
    heads and auxiliary head start from the seeded initialisation, and the whole student then trains. Its
    architecture must equal the student's (refused, naming what differs, before the run directory exists).
    Read once, at the start. Empty: a random encoder."""
    percept_module: str = ""
    """A frozen perception module (an encoder file from ``eval/perception_probe.py --save-encoder``, or a
    composed policy such as assets/policies/push-pixels.pt) that reads the camera image with the gripper's
    position; the student is then a ``recurrent-percept`` actor (``--preset push-percept`` or
    ``pick-percept``) that sees only the module's estimate of the block, with proprioception and the goal,
    and learns the teacher's actions on it, the module's own errors included. No CNN trains: each update is
    the small recurrent controller's. Evaluation, ``robo-asym eval RUN`` and ``robo-asym export RUN`` use the
    module the same way (export writes the composed pixel policy), as for ``robo-asym train
    --percept-module``. The module's task and view must be the run's; its file is hashed, and a resume,
    eval or export refuses a changed file. Empty: the student reads the camera itself."""
    seed: int = 0
    """Run seed: every generator (envs, mixture draws, sampling, networks, augmentation) derives from it."""
    device: str = "auto"
    """auto (CUDA when available, else CPU), cpu or cuda."""
    torch_threads: int = 0
    """torch intra-op threads (0: leave torch's default)."""

    def __post_init__(self) -> None:
        if not isinstance(self.env, EnvConfig):
            raise ValueError(f"env must be an EnvConfig, got {type(self.env).__name__}")
        if not isinstance(self.agent, AgentConfig):
            raise ValueError(f"agent must be an AgentConfig, got {type(self.agent).__name__}")
        # The critic of the saved agent is a never-trained stub (see robo_asym.distill.dagger): the cheapest kind,
        # and no RL-only loss that would ask for demonstrations.
        object.__setattr__(self, "agent", dataclasses.replace(self.agent, critic="state", bc_weight=0.0,
                                                              critic_share_actor_encoder=False))
        mode = "percept" if self.percept_module else "pixels"
        if self.env.obs_mode != mode:
            object.__setattr__(self, "env", self.env.replace(obs_mode=mode))
        if not self.percept_module:
            self.env.check_percept_error("a distilled image student", remedy="")
        object.__setattr__(self, "eval_splits", tuple(self.eval_splits))
        self._check_counts()
        self._check_rates()
        self._check_choices()
        self.agent.check_view_camera(self.env.camera, self.env.camera_fovy)
        self.agent.check_image_kind(self.env.image_kind)

    def _check_counts(self) -> None:
        for name, minimum in (("iterations", 1), ("episodes_per_iteration", 1), ("updates_per_iteration", 0),
                              ("batch_size", 1), ("seq_len", 1), ("burn_in", 0), ("num_envs", 1),
                              ("eval_every", 0), ("eval_episodes", 1), ("torch_threads", 0), ("strength_ramp", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
                raise ValueError(f"{name} must be a whole number >= {minimum}, got {v!r}")
        if self.strength_ramp > self.iterations - 1:
            raise ValueError(f"strength_ramp must be <= iterations - 1 = {self.iterations - 1}, so that the last "
                             f"iteration collects on the full split; got {self.strength_ramp}")
        steps = self.episode_steps
        if self.seq_len + self.burn_in > steps:
            raise ValueError(f"seq_len + burn_in must fit a {steps}-step {self.task} episode, "
                             f"got {self.seq_len + self.burn_in}")

    def _check_rates(self) -> None:
        if not (isinstance(self.beta0, (int, float)) and 0.0 <= self.beta0 <= 1.0):
            raise ValueError(f"beta0 must be a probability in [0, 1], got {self.beta0!r}")
        if not (isinstance(self.beta_decay, (int, float)) and 0.0 <= self.beta_decay <= 1.0):
            raise ValueError(f"beta_decay must be in [0, 1] (beta_i = beta0 * beta_decay**i), got {self.beta_decay!r}")
        if not (isinstance(self.lr, (int, float)) and math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr must be > 0, got {self.lr!r}")

    def _check_choices(self) -> None:
        from robo_asym.randomisation import available_splits

        if self.percept_module:
            check_percept_module(self.agent, self.env)
            if self.init_encoder:  # (agent.freeze_encoder is refused by the AgentConfig of a percept actor)
                raise ValueError("init_encoder is for a pixel student's CNN, and a percept_module student has none "
                                 "(its frozen module reads the camera); drop it")
        elif self.agent.actor in PERCEPT_ACTOR_KINDS:
            raise ValueError(f"actor {self.agent.actor!r} reads obs['percept'], the simulator's own block position, "
                             "which no robot has; give percept_module (--percept-module: an encoder file or a composed "
                             "policy) so that "
                             f"the student reads a module's estimate, or use a pixel actor ({list(PIXEL_ACTOR_KINDS)})")
        elif self.agent.actor not in PIXEL_ACTOR_KINDS:
            raise ValueError(f"the student must be a pixel actor (one of {list(PIXEL_ACTOR_KINDS)}), or "
                             f"'recurrent-percept' with percept_module; got actor {self.agent.actor!r}: a state "
                             "actor reads privileged state and cannot be deployed")
        if self.agent.freeze_encoder and not self.init_encoder:
            raise ValueError("agent.freeze_encoder keeps the student's CNN at the weights it starts from, and this "
                             "run's start is random; give init_encoder (a saved encoder) or leave freeze_encoder off")
        splits = available_splits()
        for s in self.eval_splits:
            if s not in splits:
                raise ValueError(f"unknown randomisation split {s!r}; valid: {splits}")
        for name, valid in (("eval_weights", ACTOR_WEIGHTS), ("device", DEVICES)):
            if getattr(self, name) not in valid:
                raise ValueError(f"unknown {name} {getattr(self, name)!r}; valid: {list(valid)}")

    @property
    def task(self) -> str:
        return self.env.task

    @property
    def episode_steps(self) -> int:
        """The task's episode length (every episode runs to its time limit)."""
        from robo_asym.envs.tasks import get_task

        return get_task(self.env.task).max_episode_steps

    def beta(self, iteration: int) -> float:
        """``beta_i = beta0 * beta_decay**i``: the teacher's share of iteration ``i``'s episodes."""
        return float(self.beta0 * self.beta_decay**iteration)

    def collect_strength(self, iteration: int) -> float:
        """The randomisation strength of iteration ``iteration``'s episodes (see ``strength_ramp``)."""
        if self.strength_ramp == 0:
            return self.env.strength
        return self.env.strength * min(1.0, iteration / self.strength_ramp)

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["eval_splits"] = list(self.eval_splits)
        d["env"] = self.env.replace(randomization=self.env.split).to_dict()
        d["agent"] = self.agent.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> DistillConfig:
        d = dict(d)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown DistillConfig field(s) {sorted(unknown)}; valid: {sorted(names)}")
        agent = d.pop("agent", None)
        env = d.pop("env", None)
        if "eval_splits" in d:
            d["eval_splits"] = tuple(d["eval_splits"])
        return cls(agent=agent if isinstance(agent, AgentConfig) else AgentConfig.from_dict(agent or {}),
                   env=env if isinstance(env, EnvConfig) else EnvConfig.from_dict(env or {}), **d)
