r"""The actor as a policy: network, Polyak target, normalisers, acting, sequence unroll, export.

:class:`ActorPolicy` owns everything needed to act and nothing needed to learn a value: no
critic exists in it.  The RL learner (:class:`robo_asym.algorithms.learner.Learner`) trains one;
a student distilled from it (e.g. by DAgger) is the same type, built from the same
:class:`~robo_asym.algorithms.config.AgentConfig` (only its actor fields are read: ``actor``,
``core``, ``frame_stack``, the encoder and MLP sizes, ``encoder_precision``, ``explore_noise``,
``random_eps``, ``norm_clip`` and ``norm_eps``).

The actor kind is never branched on here: every kind implements
:class:`robo_asym.networks.SequenceActor`, which reads its own inputs from an observation dict
(acting) and from a prepared :class:`robo_asym.networks.SequenceInputs` (training).  Pixel
actors read only :func:`robo_asym.specs.actor_view`.

Acting (``act``), with ``mu`` the online actor or its Polyak target ``mubar``::

    a_t = mu(h_t)                                                    (explore=False)
    a_t = clip(mu(h_t) + sigma_e * eps_t, -1, 1),   eps_t ~ N(0, I)  (explore=True, sigma_e = explore_noise)
    a_t <- u_t ~ U[-1, 1]^A  with probability random_eps, per episode   (explore=True)

``h_t`` is carried in :class:`AgentHidden` (the actor's own memory plus the executed previous
action).  Draws from the generator, in order: ``eps`` ``(B, A)``, then, when ``random_eps > 0``,
``u`` ``(B, A)`` and the per-row choice ``(B, 1)``.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor, nn

from robo_asym.algorithms.config import AgentConfig, check_actor_weights
from robo_asym.algorithms.unroll import unroll
from robo_asym.networks import (
    PIXEL_ACTOR_KINDS,
    ActorKind,
    ActorOutput,
    ExportedPixelActor,
    FrameStackPixelActor,
    RecurrentPerceptActor,
    RecurrentPixelActor,
    RunningNormalizer,
    SequenceActor,
    SequenceInputs,
    StateActor,
    init_weights_,
    set_encoder_precision,
)
from robo_asym.networks.pretrained import load_encoder_weights
from robo_asym.specs import ACHIEVED_GOAL, DESIRED_GOAL, IMAGE, PERCEPT, PROPRIO, STATE, ObsSpec


class AgentHidden(NamedTuple):
    """Rollout memory carried between ``act`` calls (opaque to the training loop)."""

    prev_action: Tensor  # (B, A): the action executed at the previous step (with noise)
    actor: tuple[Tensor, ...]  # the actor's own hidden: (h,), (h, c), frame buffer, or ()


def _image_shape(spec: ObsSpec) -> tuple[int, int, int]:
    if spec.image_shape is None:
        raise ValueError("obs_spec.image_shape is required by this agent configuration but missing")
    return spec.image_shape


def _encoder_kwargs(cfg: AgentConfig) -> dict[str, Any]:
    return dict(encoder_channels=cfg.encoder_channels, encoder_strides=cfg.encoder_strides,
                feature_dim=cfg.feature_dim, encoder_head=cfg.encoder_head)


#: How each actor kind is built from the config and the observation spec.
ACTOR_BUILDERS: dict[ActorKind, Callable[[AgentConfig, ObsSpec], SequenceActor]] = {
    "recurrent": lambda cfg, spec: RecurrentPixelActor(
        _image_shape(spec), spec.proprio_dim, spec.goal_dim, spec.action_dim,
        core=cfg.core, rnn_hidden_dim=cfg.rnn_hidden_dim, mlp_hidden=cfg.mlp_hidden, **_encoder_kwargs(cfg),
    ),
    "frame-stack": lambda cfg, spec: FrameStackPixelActor(
        _image_shape(spec), spec.proprio_dim, spec.goal_dim, spec.action_dim,
        frame_stack=cfg.frame_stack, mlp_hidden=cfg.mlp_hidden, **_encoder_kwargs(cfg),
    ),
    "state": lambda cfg, spec: StateActor(spec.state_dim, spec.goal_dim, spec.action_dim, cfg.mlp_hidden),
    "recurrent-percept": lambda cfg, spec: RecurrentPerceptActor(
        spec.percept_dim, spec.proprio_dim, spec.goal_dim, spec.action_dim,
        core=cfg.core, rnn_hidden_dim=cfg.rnn_hidden_dim, mlp_hidden=cfg.mlp_hidden,
    ),
}


_ENCODER_FIELDS = ("encoder_channels", "encoder_strides", "feature_dim", "encoder_head")
#: Per actor kind, the AgentConfig fields that fix what its weights mean (with the normalisers' clip and
#: eps, which fix what its inputs mean): two actors of one kind whose configs agree on these, and whose
#: observation shapes agree, can take each other's weights.
ACTOR_ARCHITECTURE_FIELDS: dict[ActorKind, tuple[str, ...]] = {
    "recurrent": ("core", "rnn_hidden_dim", "mlp_hidden", *_ENCODER_FIELDS, "norm_clip", "norm_eps"),
    "frame-stack": ("frame_stack", "mlp_hidden", *_ENCODER_FIELDS, "norm_clip", "norm_eps"),
    "state": ("mlp_hidden", "norm_clip", "norm_eps"),
    "recurrent-percept": ("core", "rnn_hidden_dim", "mlp_hidden", "norm_clip", "norm_eps"),
}
#: Per actor kind, the observation shape besides proprio, goal and action that its weights depend on.
_ACTOR_SHAPE: dict[ActorKind, str] = {"recurrent": "image_shape", "frame-stack": "image_shape", "state": "state_dim",
                                      "recurrent-percept": "percept_dim"}


def actor_mismatch(a: AgentConfig, a_spec: ObsSpec, b: AgentConfig, b_spec: ObsSpec) -> list[str]:
    """What keeps actor ``b``'s weights from fitting actor ``a`` (empty: they fit): the actor kind, or
    each differing architecture field and observation shape, as ``"field: a vs b"``."""
    if a.actor != b.actor:
        return [f"actor: {a.actor!r} vs {b.actor!r}"]
    out = [f"{name}: {getattr(a, name)!r} vs {getattr(b, name)!r}" for name in ACTOR_ARCHITECTURE_FIELDS[a.actor]
           if getattr(a, name) != getattr(b, name)]
    shapes = ("proprio_dim", "goal_dim", "action_dim", _ACTOR_SHAPE[a.actor])
    out += [f"{name}: {getattr(a_spec, name)!r} vs {getattr(b_spec, name)!r}" for name in shapes
            if getattr(a_spec, name) != getattr(b_spec, name)]
    return out


def frozen_copy(module: nn.Module) -> nn.Module:
    """A deep copy of ``module`` without gradients (a target network)."""
    target = copy.deepcopy(module)
    target.requires_grad_(False)
    return target


@torch.no_grad()
def polyak_update_(target: nn.Module, source: nn.Module, tau: float) -> None:
    """``theta_bar <- (1 - tau) theta_bar + tau theta`` for every parameter, in place."""
    for tp, sp in zip(target.parameters(), source.parameters()):
        tp.lerp_(sp, tau)


def randn(generator: torch.Generator, shape: tuple[int, ...], device: torch.device) -> Tensor:
    """``N(0, 1)`` samples drawn on the generator's device, moved to ``device``."""
    return torch.randn(shape, generator=generator, device=generator.device).to(device)


def rand(generator: torch.Generator, shape: tuple[int, ...], device: torch.device) -> Tensor:
    """``U[0, 1)`` samples drawn on the generator's device, moved to ``device``."""
    return torch.rand(shape, generator=generator, device=generator.device).to(device)


class ActorPolicy:
    """A goal-conditioned actor with its Polyak target and observation normalisers.

    Args:
        cfg: the agent config; only its actor fields are read (see the module docstring).
        obs_spec: observation shapes (``image_shape=None`` for state-only environments).
        device: where the networks live.
        generator: the only source of randomness (initialisation and exploration noise).
    """

    def __init__(self, cfg: AgentConfig, obs_spec: ObsSpec, device: torch.device, generator: torch.Generator) -> None:
        if not isinstance(cfg, AgentConfig):
            raise ValueError(f"cfg must be an AgentConfig, got {type(cfg).__name__}")
        if not isinstance(generator, torch.Generator):
            raise ValueError(f"generator must be a torch.Generator, got {type(generator).__name__}")
        if cfg.uses_pixel_actor and obs_spec.image_shape is None:
            raise ValueError(
                f"actor {cfg.actor!r} needs images but obs_spec.image_shape is None; "
                "use actor='state' for state-only environments"
            )
        if cfg.uses_percept_actor and not obs_spec.percept_dim:
            raise ValueError(f"actor {cfg.actor!r} reads obs['percept'] but obs_spec.percept_dim is 0; "
                             "make the env with obs_mode='percept'")
        self.cfg = cfg
        self.obs_spec = obs_spec
        self.device = torch.device(device)
        self.generator = generator
        # Build under a forked global RNG (construction-time default inits are discarded and the
        # global state is left untouched), then initialise from the generator.
        with torch.random.fork_rng(devices=[]):
            norm = dict(clip=cfg.norm_clip, eps=cfg.norm_eps)
            self.normalizers = nn.ModuleDict({
                PROPRIO: RunningNormalizer(obs_spec.proprio_dim, **norm),
                "goal": RunningNormalizer(obs_spec.goal_dim, **norm),
                STATE: RunningNormalizer(obs_spec.state_dim, **norm),
                # only in obs_mode="percept", so that other runs' checkpoints keep their keys
                **({PERCEPT: RunningNormalizer(obs_spec.percept_dim, **norm)} if obs_spec.percept_dim else {}),
            }).to(self.device)
            self.actor: SequenceActor = ACTOR_BUILDERS[cfg.actor](cfg, obs_spec)
            self.actor.to(self.device)
            set_encoder_precision(self.actor, cfg.encoder_precision)
        init_weights_(self.actor, generator)
        if cfg.freeze_encoder:  # no optimiser holds it, and no update builds its backward graph
            self.actor.encoder.requires_grad_(False)  # type: ignore[union-attr]
        self.actor_target: SequenceActor = frozen_copy(self.actor)  # type: ignore[assignment]

    # ------------------------------------------------------------------ normalisers
    @property
    def proprio_norm(self) -> RunningNormalizer:
        return self.normalizers[PROPRIO]  # type: ignore[return-value]

    @property
    def goal_norm(self) -> RunningNormalizer:
        return self.normalizers["goal"]  # type: ignore[return-value]

    @property
    def state_norm(self) -> RunningNormalizer:
        return self.normalizers[STATE]  # type: ignore[return-value]

    @property
    def percept_norm(self) -> RunningNormalizer | None:
        """The percept normaliser (None unless ``obs_spec.percept_dim``)."""
        return self.normalizers[PERCEPT] if PERCEPT in self.normalizers else None  # type: ignore[return-value]

    def update_normalizers(self, episode_obs: Mapping[str, np.ndarray], actor_frozen: bool = False) -> None:
        """Merge an episode's (or a batch of episodes') observations into the running stats.

        ``actor_frozen`` (a critic warm-up): the normalisers the actor reads stay as they are, since its
        frozen weights must go on reading what they learnt on; only the critic's own, the privileged
        ``state`` (unless the actor is the state actor), learn.

        ``episode_obs``: key -> ``(..., dim)`` arrays.  ``proprio`` updates the proprio
        normaliser, ``desired_goal`` and ``achieved_goal`` both update the goal normaliser
        (achieved goals are HER's relabelling candidates), ``state`` the state normaliser,
        ``percept`` the percept normaliser (obs_mode="percept").  Other keys (``image``) are ignored.
        All-zero ``percept`` rows are flickered steps (the blank a flicker gives; a block on the table is
        never at the origin): they are left out, so that flicker does not shrink the statistics' mean
        and inflate their spread.
        """
        routes = ((PROPRIO, self.proprio_norm), (DESIRED_GOAL, self.goal_norm),
                  (ACHIEVED_GOAL, self.goal_norm), (STATE, self.state_norm))
        if self.percept_norm is not None:
            routes += ((PERCEPT, self.percept_norm),)
        if actor_frozen:
            routes = tuple((key, norm) for key, norm in routes if key == STATE and self.cfg.actor != "state")
            if not any(key in episode_obs for key, _ in routes):
                return
        used = [key for key, _ in routes if key in episode_obs]
        if not used:
            raise ValueError(
                f"update_normalizers got keys {sorted(episode_obs)}; expected some of "
                f"{[key for key, _ in routes]}"
            )
        for key, norm in routes:
            if key in episode_obs:
                x = episode_obs[key]
                if key == PERCEPT:
                    rows = x.detach().cpu().numpy() if isinstance(x, Tensor) else np.asarray(x)
                    rows = rows.reshape(-1, rows.shape[-1])
                    x = rows[np.any(rows != 0, axis=1)]
                norm.update(x)

    def sequence_inputs(self, obs: Mapping[str, Tensor], prev_action: Tensor, first: Tensor) -> SequenceInputs:
        """Normalised network inputs from raw ``(B, T, ...)`` tensors; keys absent from ``obs`` stay None.

        ``image`` passes through (uint8); ``proprio``, ``desired_goal``, ``state`` and ``percept`` are normalised.
        """
        state, proprio, percept = obs.get(STATE), obs.get(PROPRIO), obs.get(PERCEPT)
        if percept is not None and self.percept_norm is None:
            raise ValueError("obs['percept'] given, but this policy's obs_spec has no percept (percept_dim 0)")
        return SequenceInputs(
            image=obs.get(IMAGE),
            proprio=None if proprio is None else self.proprio_norm(proprio),
            goal=self.goal_norm(obs[DESIRED_GOAL]),
            state=None if state is None else self.state_norm(state),
            prev_action=prev_action,
            first=first,
            percept=None if percept is None else self.percept_norm(percept),  # type: ignore[misc]
        )

    # ------------------------------------------------------------------ acting
    def actor_weights(self, weights: str = "online") -> SequenceActor:
        """The online actor or its Polyak target (see :data:`~robo_asym.algorithms.config.ACTOR_WEIGHTS`)."""
        return self.actor if check_actor_weights(weights) == "online" else self.actor_target

    def initial_hidden(self, batch_size: int) -> AgentHidden:
        """Memory for ``batch_size`` parallel episodes before their first step."""
        return AgentHidden(
            prev_action=torch.zeros(batch_size, self.obs_spec.action_dim, device=self.device),
            actor=self.actor.initial_hidden(batch_size, self.device),
        )

    def step_inputs(self, obs: Mapping[str, np.ndarray], prev_action: Tensor, first: Tensor) -> SequenceInputs:
        """One step (``T = 1``) of inputs from an observation dict, reading only the actor kind's keys.

        ``prev_action`` ``(B, A)``, ``first`` bool ``(B,)``.
        """
        tensors = {
            key: torch.as_tensor(
                np.asarray(value), dtype=torch.uint8 if key == IMAGE else torch.float32, device=self.device
            ).unsqueeze(1)
            for key, value in self.actor.select_obs(obs).items()
        }
        return self.sequence_inputs(tensors, prev_action.unsqueeze(1), first.unsqueeze(1))

    @torch.no_grad()
    def act(
        self,
        obs: Mapping[str, np.ndarray],
        hidden: AgentHidden,
        first: np.ndarray,
        explore: bool,
        weights: str = "online",
    ) -> tuple[np.ndarray, AgentHidden]:
        """One step for ``B`` parallel episodes.

        Args:
            obs: ``image`` uint8 ``(B, H, W, 3)``, ``proprio`` ``(B, P)``, ``desired_goal``
                ``(B, G)`` (for actor ``"state"``: ``state`` ``(B, D)`` and ``desired_goal``).
                Any other key is ignored: pixel actors read only :func:`robo_asym.specs.actor_view`.
            hidden: from :meth:`initial_hidden` or the previous call.
            first: bool ``(B,)``, True at an episode's step 0 (memory is reset there).
            explore: add ``N(0, explore_noise^2)`` (and ``random_eps`` uniform actions),
                clipped to [-1, 1].
            weights: ``"online"`` (the trained actor) or ``"target"`` (its Polyak average);
                see :data:`~robo_asym.algorithms.config.ACTOR_WEIGHTS`.

        Returns:
            actions float32 ``(B, A)`` in [-1, 1] and the new hidden (which remembers the
            returned, possibly noisy, action as the next step's previous action).
        """
        actor = self.actor_weights(weights)
        first_t = torch.as_tensor(np.asarray(first, dtype=bool), device=self.device).reshape(-1)
        b = first_t.shape[0]
        if hidden.prev_action.shape[0] != b:
            raise ValueError(f"hidden is for batch {hidden.prev_action.shape[0]}, first has {b}")
        out = actor.run(self.step_inputs(obs, hidden.prev_action, first_t), hidden.actor)
        action = out.action.squeeze(1)
        if explore:
            action = self.explore(action)
        return action.cpu().numpy().astype(np.float32), AgentHidden(action.clone(), out.hidden)

    def explore(self, action: Tensor) -> Tensor:
        """Gaussian exploration noise, then ``random_eps`` uniform actions: ``(B, A)`` -> ``(B, A)``."""
        shape = tuple(action.shape)
        action = (action + self.cfg.explore_noise * randn(self.generator, shape, self.device)).clamp(-1.0, 1.0)
        if self.cfg.random_eps > 0:
            uniform = rand(self.generator, shape, self.device) * 2.0 - 1.0
            pick = rand(self.generator, (shape[0], 1), self.device) < self.cfg.random_eps
            action = torch.where(pick, uniform, action)
        return action

    # ------------------------------------------------------------------ training helpers
    def unroll(self, actor: SequenceActor, seq: SequenceInputs, stop: int, grad_from: int) -> ActorOutput:
        """Run ``actor`` (online or target) over frames ``[0, stop)`` of ``seq`` from a zero memory.

        Frames before ``grad_from`` run without gradient (R2D2 burn-in); the memory carries over.
        """

        def run(start: int, end: int, hidden: tuple[Tensor, ...]) -> tuple[ActorOutput, tuple[Tensor, ...]]:
            out = actor.run(seq.window(start, end), hidden)
            return out, out.hidden

        outs = unroll(run, actor.initial_hidden(seq.first.shape[0], self.device), stop, grad_from)
        action = torch.cat([o.action for o in outs], dim=1)
        feats = [o.features for o in outs]
        features = torch.cat(feats, dim=1) if all(f is not None for f in feats) else None  # type: ignore[arg-type]
        return ActorOutput(action, outs[-1].hidden, features)

    def init_encoder(self, saved: dict[str, Any]) -> None:
        """Start the actor's image encoder and its target's from a saved encoder
        (:func:`robo_asym.networks.pretrained.read_encoder`); the rest of the actor keeps its initialisation."""
        encoder = getattr(self.actor, "encoder", None)
        if encoder is None:
            raise ValueError(f"actor {self.cfg.actor!r} has no image encoder to start from a saved one")
        load_encoder_weights(encoder, saved)
        load_encoder_weights(self.actor_target.encoder, saved)

    def soft_update_target(self, tau: float) -> None:
        """Polyak-average the target actor towards the online one (rate ``tau``)."""
        polyak_update_(self.actor_target, self.actor, tau)

    # ------------------------------------------------------------------ precision / export / checkpoints
    def use_encoder_precision(self, precision: str) -> None:
        """Run the actor's conv stacks (online and target) in ``precision`` from now on."""
        for module in (self.actor, self.actor_target):
            set_encoder_precision(module, precision)  # type: ignore[arg-type]
        self.cfg = dataclasses.replace(self.cfg, encoder_precision=precision)  # type: ignore[arg-type]

    def actor_for_export(self, weights: str = "online") -> ExportedPixelActor:
        """A standalone copy of the pixel actor (``weights``: online or target) with its normalisers,
        in eval mode, on the CPU.

        ``forward(image uint8 (B, H, W, 3), proprio (B, P), desired_goal (B, G),
        prev_action (B, A), hidden, first bool (B,)) -> (action (B, A), hidden)``; start
        from ``initial_hidden(B).actor``.  Traceable with ``torch.jit.trace``.
        Raises ``ValueError`` for actor ``"state"`` (privileged, not deployable).
        """
        actor = self.actor_weights(weights)
        if self.cfg.actor not in PIXEL_ACTOR_KINDS:
            why = ("reads obs['percept'], a perfect perception module's output that no real robot has"
                   if self.cfg.uses_percept_actor else "reads privileged state")
            raise ValueError(f"actor {self.cfg.actor!r} {why}, and cannot be exported; "
                             f"exportable actors: {PIXEL_ACTOR_KINDS}")
        exported = ExportedPixelActor(
            set_encoder_precision(copy.deepcopy(actor), "float32"),  # type: ignore[arg-type]
            copy.deepcopy(self.proprio_norm),
            copy.deepcopy(self.goal_norm),
        )
        exported.requires_grad_(False)
        return exported.cpu().eval()  # a robot computer runs it on its CPU, whatever trained it

    def trainable_actor_parameters(self) -> list[nn.Parameter]:
        """The actor's parameters an optimiser trains: all of them, less the CNN with ``cfg.freeze_encoder``."""
        return [p for p in self.actor.parameters() if p.requires_grad]

    def num_parameters(self) -> int:
        """Trainable parameters of the actor (the target, the normalisers and a frozen encoder are not trained)."""
        return sum(p.numel() for p in self.trainable_actor_parameters())

    def state_dict(self) -> dict[str, Any]:
        """``actor``, ``actor_target`` and ``normalizers`` state dicts."""
        return {
            "actor": self.actor.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "normalizers": self.normalizers.state_dict(),
        }

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict` output (extra keys, e.g. a whole agent checkpoint's, are ignored)."""
        self.actor.load_state_dict(d["actor"])
        self.actor_target.load_state_dict(d["actor_target"])
        self.normalizers.load_state_dict(d["normalizers"])

    def warm_start(self, d: Mapping[str, Any], weights: str = "online") -> None:
        """Start from another policy's :meth:`state_dict` ``d`` (a distilled student, say): its ``weights``
        actor (online or target) becomes both this actor and its target, and its normalisers are taken
        too (the weights expect inputs scaled by them). The caller checks that the architectures fit
        (:func:`actor_mismatch`)."""
        check_actor_weights(weights)
        source = d["actor" if weights == "online" else "actor_target"]
        self.actor.load_state_dict(source)
        self.actor_target.load_state_dict(source)
        self.normalizers.load_state_dict(d["normalizers"])
