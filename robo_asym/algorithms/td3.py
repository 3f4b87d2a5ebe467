r"""Asymmetric TD3 / DDPG with memory-based actors and privileged critics.

One agent class, :class:`AsymmetricAgent`; the actor kind, critic kind and update rule are
configuration (:class:`robo_asym.algorithms.config.AgentConfig`).

Notation
--------
``o_t`` actor observation (image, proprio, desired goal), ``s_t`` privileged simulator state,
``g`` the (relabelled) goal, ``h_t = (o_0, a_0, ..., a_{t-1}, o_t)`` the actor's history,
``mu_theta`` the deterministic actor and ``mubar`` its Polyak target, ``Q_j`` / ``Qbar_j``
the critic heads and their targets, ``d = gamma``.  Episodes end only by time limit, so the
TD target always bootstraps (no ``1 - done``), and with rewards in {-1, 0} the return lies in
``[-1/(1-gamma), 0]``; the target is clipped to that range (HER baselines' ``clip_return``).

Target action (TD3 target policy smoothing, Fujimoto et al. 2018; DDPG: ``sigma = 0``)::

    a'_{t+1} = clip(mubar(x_{t+1}) + clip(eps, -c, c), -1, 1),   eps ~ N(0, sigma^2)

with ``x = h`` for pixel actors (the target actor unrolled over the whole sequence) and
``x = s`` for the state actor.  Targets by critic kind (TD3 takes ``min_j``; DDPG has one head)::

    state:          y_t = r_t + gamma * min_j Qbar_j(s_{t+1}, g, a'_{t+1})            (Pinto et al. 2018)
    history-state:  y_t = r_t + gamma * min_j Qbar_j(h_{t+1}, s_{t+1}, g, a'_{t+1})   (Baisero & Amato 2022)
    history:        y_t = r_t + gamma * min_j Qbar_j(h_{t+1}, g, a'_{t+1})            (symmetric)

    y_t <- clip(y_t, -1/(1-gamma), 0)                          (if clip_target)

Losses over the training mask ``m_t`` (``train_mask`` and both frames valid)::

    L_Q  = sum_j  sum_t m_t (Q_j(c_t, g, a_t) - y_t)^2 / sum_t m_t
    L_mu = - sum_t m_t Q_1(c_t, g, mu(x_t)) / sum_t m_t  +  lambda_a * mean_t m_t ||mu(x_t)||^2 / A
    L_aux = sum_t m'_t ||W z_t + b - norm(achieved_goal_t)||^2 / (3 sum_t m'_t)   (pixel actors)
    L_bc  = sum_t m_t d_t f_t ||mu(x_t) - a_t||^2 / (A sum_t m_t d_t)          (demonstrations)
    f_t   = 1[Q_1(c_t, g, a_t) > Q_1(c_t, g, mu(x_t))]                       (Q-filter; else f_t = 1)

``c_t`` are the critic's inputs at ``t`` (state, history features, or both); for history
critics the actor loss reuses the ``c_t`` computed in the same update's critic step, detached
(as DrQ-v2 reuses the critic encoder's features).  ``lambda_a`` is HER's ``action_l2`` on the
[-1, 1] actions.  The actor optimiser minimises ``L_mu + aux_weight * L_aux + bc_weight * L_bc``;
the auxiliary linear head ``(W, b)`` reads the actor's image features ``z_t`` and is never an
input.  ``d_t`` marks steps of demonstration episodes (``batch.demo``); ``L_bc`` is the
behaviour-cloning loss of Nair et al. 2018 ("Overcoming Exploration in Reinforcement Learning
with Demonstrations"), whose Q-filter ``f_t`` clones a demonstrated action only where the
critic rates it above the actor's own.  The goal is the batch's (possibly hindsight) goal, as
Nair et al. also relabel demonstrations.

Sequences and cost
------------------
A batch holds ``(B, S+1)`` frames with ``S = burn_in + seq_len``.  Every network encodes each
frame of the batch once per update: ``o_t`` and ``o_{t+1}`` come from the same pass.  The
first ``burn_in`` steps (the columns before the first ``train_mask`` entry) run under
``torch.no_grad`` and only warm up recurrent state (R2D2, Kapturowski et al. 2019); the
window start is treated as an episode start (zero recurrent state, repeated frame, zero
previous action).  Targets run over all ``S+1`` frames without gradient; online networks over
frames ``0..S-1``.  The ``state`` critic touches no image, so a critic-only update with
``critic="state"`` costs one forward pass of the target actor's CNN.  The training loop calls
``update(batch, update_actor=(i % agent.policy_delay == 0))``; targets are soft-updated with
the actor, as in TD3 (every update for DDPG).

DrQ random shifts (Kostrikov et al. 2020) are applied once to the batch's images, one shift
per sequence shared along time, and all networks (online and target) see the same shifted
frames; ``act`` never augments.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping
from typing import Any, NamedTuple, TypeVar

import numpy as np
import torch
from torch import Tensor, nn

from robo_asym.algorithms.config import AgentConfig, check_actor_weights
from robo_asym.networks import (
    ActorOutput,
    Critic,
    ExportedPixelActor,
    FrameStackPixelActor,
    HistoryEncoder,
    RecurrentPixelActor,
    RunningNormalizer,
    StateActor,
    init_weights_,
    random_conv,
    random_shift,
    set_encoder_precision,
)
from robo_asym.specs import (
    ACHIEVED_GOAL,
    DESIRED_GOAL,
    IMAGE,
    PROPRIO,
    STATE,
    ActorObs,
    ObsSpec,
    actor_view,
)

CHECKPOINT_FORMAT = 1


class NonFiniteLossError(RuntimeError):
    """A loss was NaN or infinite; raised before any optimiser step.

    ``name`` is the metric name of the offending loss (e.g. ``"losses/critic"``).
    """

    def __init__(self, name: str, value: float) -> None:
        super().__init__(f"non-finite {name}: {value}")
        self.name = name
        self.value = value


class TorchBatch(NamedTuple):
    """A replay batch as tensors on the agent's device (see :func:`batch_to_torch`)."""

    obs: dict[str, Tensor]  # key -> (B, S+1, ...); image uint8, the rest float32
    action: Tensor  # (B, S, A) float32
    reward: Tensor  # (B, S) float32
    is_first: Tensor  # (B, S+1) bool
    valid: Tensor  # (B, S+1) bool
    train_mask: Tensor  # (B, S) bool
    demo: Tensor | None = None  # (B,) bool: sequence from a demonstration episode; None = none is


def batch_to_torch(her_batch: Any, device: torch.device | str) -> TorchBatch:
    """Convert a replay ``HerBatch`` (any object with the fields below) to a :class:`TorchBatch`.

    Reads ``obs`` (dict of ``(B, S+1, ...)`` arrays), ``action`` ``(B, S, A)``, ``reward``
    ``(B, S)``, ``is_first`` ``(B, S+1)``, ``valid`` ``(B, S+1)``, ``train_mask`` ``(B, S)``.
    ``goal`` and ``relabelled`` are not needed (``obs["desired_goal"]`` carries the goal); an
    optional ``demo`` ``(B,)`` marks demonstration sequences (for the BC loss).
    Images stay uint8; other observations become float32; masks become bool.
    """
    dev = torch.device(device)

    def tensor(x: Any, dtype: torch.dtype) -> Tensor:
        return torch.as_tensor(np.asarray(x)).to(device=dev, dtype=dtype)

    obs: dict[str, Tensor] = {}
    for key, value in her_batch.obs.items():
        obs[key] = tensor(value, torch.uint8 if key == IMAGE else torch.float32)
    return TorchBatch(
        obs=obs,
        action=tensor(her_batch.action, torch.float32),
        reward=tensor(her_batch.reward, torch.float32),
        is_first=tensor(her_batch.is_first, torch.bool),
        valid=tensor(her_batch.valid, torch.bool),
        train_mask=tensor(her_batch.train_mask, torch.bool),
        demo=None if getattr(her_batch, "demo", None) is None else tensor(her_batch.demo, torch.bool),
    )


class AgentHidden(NamedTuple):
    """Rollout memory carried between ``act`` calls (opaque to the training loop)."""

    prev_action: Tensor  # (B, A): the action executed at the previous step (with noise)
    actor: tuple[Tensor, ...]  # the actor's own hidden: (h,), (h, c), frame buffer, or ()


class _Seq(NamedTuple):
    """Normalised network inputs over ``(B, T)`` frames."""

    image: Tensor | None  # uint8 (B, T, H, W, 3), augmented for training
    proprio: Tensor  # (B, T, P) normalised
    goal: Tensor  # (B, T, G) normalised desired goal
    state: Tensor | None  # (B, T, D) normalised, when some network uses it
    prev_action: Tensor  # (B, T, A): a_{t-1}, zero at t = 0
    first: Tensor  # (B, T) bool: is_first with column 0 forced True


_T = TypeVar("_T")


def _require(x: _T | None, what: str) -> _T:
    if x is None:
        raise ValueError(f"{what} is required by this agent configuration but missing")
    return x


def _masked_mean(x: Tensor, mask: Tensor, count: Tensor) -> Tensor:
    return (x * mask).sum() / count


class AsymmetricAgent:
    """Goal-conditioned TD3/DDPG agent with pixel (or state) actors and asymmetric critics.

    Args:
        cfg: hyper-parameters and kinds (validated; a mismatch with ``obs_spec`` raises
            ``ValueError``).
        obs_spec: observation shapes (``image_shape=None`` for state-only environments).
        device: where networks live and updates run.
        generator: the only source of randomness (initialisation, augmentation, target and
            exploration noise).  Its device may differ from ``device``.
    """

    def __init__(
        self,
        cfg: AgentConfig,
        obs_spec: ObsSpec,
        device: torch.device,
        generator: torch.Generator,
    ) -> None:
        if not isinstance(cfg, AgentConfig):
            raise ValueError(f"cfg must be an AgentConfig, got {type(cfg).__name__}")
        if not isinstance(generator, torch.Generator):
            raise ValueError(f"generator must be a torch.Generator, got {type(generator).__name__}")
        has_image = obs_spec.image_shape is not None
        if cfg.uses_pixel_actor and not has_image:
            raise ValueError(
                f"actor {cfg.actor!r} needs images but obs_spec.image_shape is None; "
                "use actor='state' for state-only environments"
            )
        if cfg.uses_history_critic and not has_image:
            raise ValueError(
                f"critic {cfg.critic!r} needs images but obs_spec.image_shape is None; "
                "use critic='state' for state-only environments"
            )
        self.cfg = cfg
        self.obs_spec = obs_spec
        self.device = torch.device(device)
        self.generator = generator
        self.num_q = 2 if cfg.algo == "td3" else 1
        self.policy_delay = cfg.policy_delay if cfg.algo == "td3" else 1
        self.target_noise = cfg.target_noise if cfg.algo == "td3" else 0.0
        self.uses_aux = cfg.uses_pixel_actor and cfg.aux_weight > 0
        self.needs_images = cfg.uses_pixel_actor or cfg.uses_history_critic
        self.needs_state = cfg.actor == "state" or cfg.critic in ("state", "history-state")
        self.num_updates = 0
        self.num_actor_updates = 0

        # Build under a forked global RNG (construction-time default inits are discarded and
        # the global state is left untouched), then initialise from the generator.
        with torch.random.fork_rng(devices=[]):
            self._build()
        for module in (self.actor, self.critic, self.aux_head):
            if module is not None:
                init_weights_(module, generator)
        self.actor_target = self._frozen_copy(self.actor)
        self.critic_target = self._frozen_copy(self.critic)
        actor_params = list(self.actor.parameters())
        if self.aux_head is not None:
            actor_params += list(self.aux_head.parameters())
        self.actor_opt = torch.optim.Adam(actor_params, lr=cfg.actor_lr, eps=cfg.adam_eps)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr, eps=cfg.adam_eps)

    # ------------------------------------------------------------------ construction
    def _build(self) -> None:
        cfg, spec = self.cfg, self.obs_spec
        enc = dict(
            encoder_channels=cfg.encoder_channels,
            encoder_strides=cfg.encoder_strides,
            feature_dim=cfg.feature_dim,
        )
        norm = dict(clip=cfg.norm_clip, eps=cfg.norm_eps)
        self.normalizers = nn.ModuleDict(
            {
                PROPRIO: RunningNormalizer(spec.proprio_dim, **norm),
                "goal": RunningNormalizer(spec.goal_dim, **norm),
                STATE: RunningNormalizer(spec.state_dim, **norm),
            }
        ).to(self.device)
        self.actor: nn.Module
        if cfg.actor == "recurrent":
            self.actor = RecurrentPixelActor(
                _require(spec.image_shape, "obs_spec.image_shape"), spec.proprio_dim, spec.goal_dim, spec.action_dim,
                core=cfg.core, rnn_hidden_dim=cfg.rnn_hidden_dim, mlp_hidden=cfg.mlp_hidden, **enc,
            )
        elif cfg.actor == "frame-stack":
            self.actor = FrameStackPixelActor(
                _require(spec.image_shape, "obs_spec.image_shape"), spec.proprio_dim, spec.goal_dim, spec.action_dim,
                frame_stack=cfg.frame_stack, mlp_hidden=cfg.mlp_hidden, **enc,
            )
        else:
            self.actor = StateActor(spec.state_dim, spec.goal_dim, spec.action_dim, cfg.mlp_hidden)
        history: HistoryEncoder | None = None
        if cfg.uses_history_critic:
            history = HistoryEncoder(
                None if cfg.critic_share_actor_encoder else spec.image_shape,
                spec.proprio_dim, spec.action_dim,
                core=cfg.core, rnn_hidden_dim=cfg.rnn_hidden_dim, **enc,
            )
        self.critic = Critic(
            cfg.critic, self.num_q, spec.state_dim, spec.goal_dim, spec.action_dim,
            cfg.mlp_hidden, history,
        )
        self.aux_head: nn.Linear | None = (
            nn.Linear(cfg.feature_dim, spec.goal_dim) if self.uses_aux else None
        )
        self.actor.to(self.device)
        self.critic.to(self.device)
        if self.aux_head is not None:
            self.aux_head.to(self.device)
        set_encoder_precision(self.actor, cfg.encoder_precision)
        set_encoder_precision(self.critic, cfg.encoder_precision)

    def use_encoder_precision(self, precision: str) -> None:
        """Run every conv stack (online and target) in ``precision`` from now on, e.g. float32 to
        evaluate a bfloat16-trained agent on a CPU without native bfloat16. Weights are unchanged."""
        for module in (self.actor, self.critic, self.actor_target, self.critic_target):
            set_encoder_precision(module, precision)
        self.cfg = dataclasses.replace(self.cfg, encoder_precision=precision)

    @staticmethod
    def _frozen_copy(module: nn.Module) -> nn.Module:
        target = copy.deepcopy(module)
        target.requires_grad_(False)
        return target

    # ------------------------------------------------------------------ randomness
    def _randn(self, shape: tuple[int, ...]) -> Tensor:
        return torch.randn(shape, generator=self.generator, device=self.generator.device).to(self.device)

    def _rand(self, shape: tuple[int, ...]) -> Tensor:
        return torch.rand(shape, generator=self.generator, device=self.generator.device).to(self.device)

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

    def update_normalizers(self, episode_obs: Mapping[str, np.ndarray]) -> None:
        """Merge an episode's (or a batch of episodes') observations into the running stats.

        ``episode_obs``: key -> ``(..., dim)`` arrays.  ``proprio`` updates the proprio
        normaliser, ``desired_goal`` and ``achieved_goal`` both update the goal normaliser
        (achieved goals are HER's relabelling candidates), ``state`` the state normaliser.
        Other keys (``image``) are ignored.
        """
        used = False
        if PROPRIO in episode_obs:
            self.proprio_norm.update(episode_obs[PROPRIO])
            used = True
        for key in (DESIRED_GOAL, ACHIEVED_GOAL):
            if key in episode_obs:
                self.goal_norm.update(episode_obs[key])
                used = True
        if STATE in episode_obs:
            self.state_norm.update(episode_obs[STATE])
            used = True
        if not used:
            raise ValueError(
                f"update_normalizers got keys {sorted(episode_obs)}; expected some of "
                f"{[PROPRIO, DESIRED_GOAL, ACHIEVED_GOAL, STATE]}"
            )

    # ------------------------------------------------------------------ acting
    def initial_hidden(self, batch_size: int) -> AgentHidden:
        """Memory for ``batch_size`` parallel episodes before their first step."""
        return AgentHidden(
            prev_action=torch.zeros(batch_size, self.obs_spec.action_dim, device=self.device),
            actor=self.actor.initial_hidden(batch_size, self.device),
        )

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
                Any other key is ignored: only :func:`robo_asym.specs.actor_view` is read.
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
        actor = self._actor_weights(weights)
        first_t = torch.as_tensor(np.asarray(first, dtype=bool), device=self.device).reshape(-1)
        b = first_t.shape[0]
        if hidden.prev_action.shape[0] != b:
            raise ValueError(f"hidden is for batch {hidden.prev_action.shape[0]}, first has {b}")
        if self.cfg.actor == "state":
            state = torch.as_tensor(np.asarray(obs[STATE]), dtype=torch.float32, device=self.device)
            goal = torch.as_tensor(np.asarray(obs[DESIRED_GOAL]), dtype=torch.float32, device=self.device)
            action, new_actor_hidden = actor.act(self.state_norm(state), self.goal_norm(goal), hidden.actor, first_t)
        else:
            view = actor_view(obs)
            if view.image is None:
                raise ValueError(f"actor {self.cfg.actor!r} needs obs['image'] (B, H, W, 3)")
            inputs = ActorObs(
                image=torch.as_tensor(np.asarray(view.image), dtype=torch.uint8, device=self.device),
                proprio=self.proprio_norm(
                    torch.as_tensor(np.asarray(view.proprio), dtype=torch.float32, device=self.device)
                ),
                desired_goal=self.goal_norm(
                    torch.as_tensor(np.asarray(view.desired_goal), dtype=torch.float32, device=self.device)
                ),
            )
            action, new_actor_hidden = actor.act(inputs, hidden.prev_action, hidden.actor, first_t)
        if explore:
            action = (action + self.cfg.explore_noise * self._randn(tuple(action.shape))).clamp(-1.0, 1.0)
            if self.cfg.random_eps > 0:
                uniform = self._rand(tuple(action.shape)) * 2.0 - 1.0
                pick = self._rand((b, 1)) < self.cfg.random_eps
                action = torch.where(pick, uniform, action)
        return action.cpu().numpy().astype(np.float32), AgentHidden(action.clone(), new_actor_hidden)

    def _actor_weights(self, weights: str) -> nn.Module:
        return self.actor if check_actor_weights(weights) == "online" else self.actor_target

    # ------------------------------------------------------------------ sequence helpers
    def _prepare(self, obs: Mapping[str, Tensor], action: Tensor, is_first: Tensor, augment: bool) -> _Seq:
        image = obs.get(IMAGE) if self.needs_images else None
        if self.needs_images and image is None:
            raise ValueError("this agent's networks need obs['image'] (B, S+1, H, W, 3)")
        if image is not None and augment and self.cfg.augment:
            image = random_shift(image, self.cfg.aug_pad, self.generator)
        if image is not None and augment and self.cfg.random_conv > 0:
            image = random_conv(image, self.cfg.random_conv, self.generator)
        state = None
        if self.needs_state:
            if STATE not in obs:
                raise ValueError(f"this agent (actor {self.cfg.actor!r}, critic {self.cfg.critic!r}) "
                                 "needs obs['state']")
            state = self.state_norm(obs[STATE])
        b = action.shape[0]
        prev = torch.cat([action.new_zeros(b, 1, action.shape[-1]), action], dim=1)
        first = is_first.clone()
        first[:, 0] = True
        return _Seq(
            image=image,
            proprio=self.proprio_norm(obs[PROPRIO]),
            goal=self.goal_norm(obs[DESIRED_GOAL]),
            state=state,
            prev_action=prev,
            first=first,
        )

    def _actor_call(self, actor: nn.Module, seq: _Seq, a: int, b: int, hidden: tuple[Tensor, ...]) -> ActorOutput:
        if self.cfg.actor == "state":
            state = _require(seq.state, "obs['state']")
            return actor(state[:, a:b], seq.goal[:, a:b], hidden, seq.first[:, a:b])
        image = _require(seq.image, "obs['image']")
        return actor(
            image[:, a:b], seq.proprio[:, a:b], seq.goal[:, a:b], seq.prev_action[:, a:b],
            hidden, seq.first[:, a:b],
        )

    def _run_actor(self, actor: nn.Module, seq: _Seq, stop: int, grad_from: int) -> ActorOutput:
        """Unroll ``actor`` over frames ``[0, stop)``; frames before ``grad_from`` without grad."""
        hidden = actor.initial_hidden(seq.first.shape[0], self.device)
        outs: list[ActorOutput] = []
        grad = torch.is_grad_enabled()
        for a, b, g in ((0, min(grad_from, stop), False), (grad_from, stop, grad)):
            if b <= a:
                continue
            with torch.set_grad_enabled(g):
                out = self._actor_call(actor, seq, a, b, hidden)
            hidden = out.hidden
            outs.append(out)
        action = torch.cat([o.action for o in outs], dim=1)
        feats = [o.features for o in outs]
        features = torch.cat(feats, dim=1) if all(f is not None for f in feats) else None  # type: ignore[arg-type]
        return ActorOutput(action, hidden, features)

    def _run_history(
        self, history: HistoryEncoder, seq: _Seq, pixels: Tensor, stop: int, grad_from: int
    ) -> Tensor:
        """History features ``c`` ``(B, stop, H)`` over frames ``[0, stop)``."""
        state = history.initial_state(seq.first.shape[0], self.device)
        outs: list[Tensor] = []
        grad = torch.is_grad_enabled()
        for a, b, g in ((0, min(grad_from, stop), False), (grad_from, stop, grad)):
            if b <= a:
                continue
            with torch.set_grad_enabled(g):
                c, state = history(
                    pixels[:, a:b], seq.proprio[:, a:b], seq.prev_action[:, a:b], state, seq.first[:, a:b]
                )
            outs.append(c)
        return torch.cat(outs, dim=1)

    def _critic_pixels(self, seq: _Seq, online: bool, actor_features: Tensor | None, stop: int) -> Tensor:
        """What the (online or target) history encoder reads: images, or shared actor features."""
        image = _require(seq.image, "obs['image']")
        if not self.cfg.critic_share_actor_encoder:
            return image
        if actor_features is not None:
            return actor_features.detach()
        actor = self.actor if online else self.actor_target
        with torch.no_grad():
            return actor.encoder(image[:, :stop])

    # ------------------------------------------------------------------ update
    def _validate_batch(self, tb: TorchBatch) -> tuple[int, int, int]:
        if tb.is_first.dim() != 2:
            raise ValueError(f"is_first must be (B, S+1), got {tuple(tb.is_first.shape)}")
        b, t1 = tb.is_first.shape
        s = t1 - 1
        if s < 1:
            raise ValueError(f"need at least 2 frames per sequence, got S+1={t1}")
        a = self.obs_spec.action_dim
        expect = {
            "action": (tb.action, (b, s, a)),
            "reward": (tb.reward, (b, s)),
            "valid": (tb.valid, (b, t1)),
            "train_mask": (tb.train_mask, (b, s)),
        }
        for name, (x, shape) in expect.items():
            if tuple(x.shape) != shape:
                raise ValueError(f"batch.{name} must be {shape}, got {tuple(x.shape)}")
        if tb.demo is not None and tuple(tb.demo.shape) != (b,):
            raise ValueError(f"batch.demo must be ({b},), got {tuple(tb.demo.shape)}")
        for key in (PROPRIO, DESIRED_GOAL):
            if key not in tb.obs:
                raise ValueError(f"batch.obs needs {key!r}; has {sorted(tb.obs)}")
        for key, x in tb.obs.items():
            if tuple(x.shape[:2]) != (b, t1):
                raise ValueError(f"batch.obs[{key!r}] must lead with (B, S+1) = {(b, t1)}, got {tuple(x.shape)}")
        cols = torch.nonzero(tb.train_mask.any(dim=0)).flatten()
        if cols.numel() == 0:
            raise ValueError("batch.train_mask has no True entry")
        return b, s, int(cols[0].item())

    def _check_finite(self, name: str, loss: Tensor) -> None:
        if not bool(torch.isfinite(loss).item()):
            raise NonFiniteLossError(name, float(loss.item()))

    def _step(self, opt: torch.optim.Optimizer, loss: Tensor) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.grad_clip_norm is not None:
            params = [p for group in opt.param_groups for p in group["params"]]
            nn.utils.clip_grad_norm_(params, self.cfg.grad_clip_norm)
        opt.step()

    @torch.no_grad()
    def _soft_update(self) -> None:
        tau = self.cfg.tau
        for target, source in ((self.actor_target, self.actor), (self.critic_target, self.critic)):
            for tp, sp in zip(target.parameters(), source.parameters()):
                tp.lerp_(sp, tau)

    def update(self, batch: Any, update_actor: bool) -> dict[str, float]:
        """One critic update, plus an actor update and target soft-update if ``update_actor``.

        ``batch``: a replay ``HerBatch`` (numpy) or a :class:`TorchBatch`.  Returns metrics
        ``losses/critic``, ``values/q_mean``, ``values/target_mean``, and, when the actor
        was updated, ``losses/actor`` and ``losses/aux`` (the latter for pixel actors with
        ``aux_weight > 0``), and ``losses/bc`` / ``bc/q_filter_pass`` when ``bc_weight > 0``
        and the batch holds demonstration steps; plus ``perf/encoder_images_fwd`` / ``perf/encoder_images_fwd_bwd``.
        Raises :class:`NonFiniteLossError` before stepping an optimiser on a NaN/inf loss.
        """
        tb = batch if isinstance(batch, TorchBatch) else batch_to_torch(batch, self.device)
        b, s, burn_in = self._validate_batch(tb)
        seq = self._prepare(tb.obs, tb.action, tb.is_first, augment=True)
        mask = (tb.train_mask & tb.valid[:, :s] & tb.valid[:, 1:] & ~tb.is_first[:, 1:]).float()
        count = mask.sum().clamp_min(1.0)
        history_kind = self.critic.history is not None
        cfg = self.cfg

        # ---- TD target (no gradient): target actor and target critic over all S+1 frames.
        with torch.no_grad():
            target_out = self._run_actor(self.actor_target, seq, s + 1, grad_from=s + 1)
            next_action = target_out.action[:, 1:]
            if self.target_noise > 0:
                noise = (self._randn(tuple(next_action.shape)) * self.target_noise).clamp(
                    -cfg.target_noise_clip, cfg.target_noise_clip
                )
                next_action = (next_action + noise).clamp(-1.0, 1.0)
            next_hist = None
            if history_kind:
                pixels = self._critic_pixels(seq, online=False, actor_features=target_out.features, stop=s + 1)
                next_hist = self._run_history(self.critic_target.history, seq, pixels, s + 1, s + 1)[:, 1:]
            next_state = seq.state[:, 1:] if self.critic.uses_state else None
            q_next = self.critic_target(next_hist, next_state, seq.goal[:, 1:], next_action).min(dim=-1).values
            target = tb.reward + cfg.gamma * q_next
            if cfg.clip_target:
                target = target.clamp(-1.0 / (1.0 - cfg.gamma), 0.0)

        # ---- online actor forward first when its CNN features feed a shared-encoder critic.
        actor_out: ActorOutput | None = None
        if update_actor:
            actor_out = self._run_actor(self.actor, seq, s, grad_from=burn_in)

        # ---- critic
        hist = None
        if history_kind:
            pixels = self._critic_pixels(
                seq, online=True, actor_features=None if actor_out is None else actor_out.features, stop=s
            )
            hist = self._run_history(self.critic.history, seq, pixels, s, burn_in)
        cur_state = seq.state[:, :s] if self.critic.uses_state else None
        q = self.critic(hist, cur_state, seq.goal[:, :s], tb.action)  # (B, S, num_q)
        critic_loss = _masked_mean((q[..., 0] - target) ** 2, mask, count)
        for j in range(1, self.num_q):
            critic_loss = critic_loss + _masked_mean((q[..., j] - target) ** 2, mask, count)
        self._check_finite("losses/critic", critic_loss)
        self._step(self.critic_opt, critic_loss)
        metrics: dict[str, float] = {
            "losses/critic": float(critic_loss.item()),
            "values/q_mean": float(_masked_mean(q[..., 0].detach(), mask, count).item()),
            "values/target_mean": float(_masked_mean(target, mask, count).item()),
        }

        # ---- actor (+ auxiliary) and targets
        if actor_out is not None:
            pi = actor_out.action  # (B, S, A)
            q_pi = self.critic(
                None if hist is None else hist.detach(), cur_state, seq.goal[:, :s], pi
            )[..., 0]
            actor_loss = -_masked_mean(q_pi, mask, count) + cfg.action_l2 * _masked_mean(
                pi.pow(2).mean(dim=-1), mask, count
            )
            self._check_finite("losses/actor", actor_loss)
            total = actor_loss
            if self.aux_head is not None and actor_out.features is not None:
                if ACHIEVED_GOAL not in tb.obs:
                    raise ValueError("the auxiliary loss needs obs['achieved_goal']; set aux_weight=0 to disable")
                aux_mask = (tb.train_mask & tb.valid[:, :s]).float()
                aux_target = self.goal_norm(tb.obs[ACHIEVED_GOAL][:, :s])
                aux_err = (self.aux_head(actor_out.features) - aux_target).pow(2).mean(dim=-1)
                aux_loss = _masked_mean(aux_err, aux_mask, aux_mask.sum().clamp_min(1.0))
                self._check_finite("losses/aux", aux_loss)
                total = total + cfg.aux_weight * aux_loss
                metrics["losses/aux"] = float(aux_loss.item())
            if cfg.bc_weight > 0 and tb.demo is not None and bool(tb.demo.any()):
                demo_mask = mask * tb.demo[:, None].float()
                demo_count = demo_mask.sum().clamp_min(1.0)
                keep = demo_mask
                if cfg.bc_q_filter:  # both values from the critic as it is now (after its step)
                    with torch.no_grad():
                        q_demo = self.critic(
                            None if hist is None else hist.detach(), cur_state, seq.goal[:, :s], tb.action
                        )[..., 0]
                    keep = demo_mask * (q_demo > q_pi.detach()).float()
                    metrics["bc/q_filter_pass"] = float((keep.sum() / demo_count).item())
                bc_err = (pi - tb.action).pow(2).mean(dim=-1)
                bc_loss = _masked_mean(bc_err, keep, demo_count)
                self._check_finite("losses/bc", bc_loss)
                total = total + cfg.bc_weight * bc_loss
                metrics["losses/bc"] = float(bc_loss.item())
            self._step(self.actor_opt, total)
            self._soft_update()
            self.num_actor_updates += 1
            metrics["losses/actor"] = float(actor_loss.item())
        self.num_updates += 1
        images = self.encoder_images_per_update(b, s + 1, burn_in, update_actor)
        metrics["perf/encoder_images_fwd"] = float(images["forward_only"])
        metrics["perf/encoder_images_fwd_bwd"] = float(images["forward_backward"])
        return metrics

    # ------------------------------------------------------------------ inspection
    @torch.no_grad()
    def critic_value(self, obs_seq: Mapping[str, np.ndarray], actions: np.ndarray) -> np.ndarray:
        """The first critic head's ``Q(c_t, g, a_t)`` along one episode: ``(T,)`` float32.

        ``obs_seq``: key -> ``(1, T+1, ...)`` arrays starting at the episode's first step;
        ``actions``: ``(1, T, A)`` the actions taken.  No augmentation.
        """
        obs = {
            k: torch.as_tensor(np.asarray(v)).to(self.device, torch.uint8 if k == IMAGE else torch.float32)
            for k, v in obs_seq.items()
        }
        act = torch.as_tensor(np.asarray(actions), dtype=torch.float32, device=self.device)
        if act.dim() != 3 or act.shape[0] != 1:
            raise ValueError(f"actions must be (1, T, A), got {tuple(act.shape)}")
        t = act.shape[1]
        is_first = torch.zeros(1, t + 1, dtype=torch.bool, device=self.device)
        is_first[:, 0] = True
        seq = self._prepare(obs, act, is_first, augment=False)
        hist = None
        if self.critic.history is not None:
            feats = None
            if self.cfg.critic_share_actor_encoder:
                feats = self.actor.encoder(_require(seq.image, "obs['image']")[:, :t])
            pixels = self._critic_pixels(seq, online=True, actor_features=feats, stop=t)
            hist = self._run_history(self.critic.history, seq, pixels, t, 0)
        state = seq.state[:, :t] if self.critic.uses_state else None
        q = self.critic(hist, state, seq.goal[:, :t], act)[0, :, 0]
        return q.cpu().numpy().astype(np.float32)

    def num_parameters(self) -> dict[str, int]:
        """Trainable parameter counts: ``actor``, ``critic``, ``aux_head`` and ``total``."""
        counts = {
            "actor": sum(p.numel() for p in self.actor.parameters()),
            "critic": sum(p.numel() for p in self.critic.parameters()),
            "aux_head": sum(p.numel() for p in self.aux_head.parameters()) if self.aux_head is not None else 0,
        }
        counts["total"] = sum(counts.values())
        return counts

    def encoder_images_per_update(
        self, batch_size: int, num_frames: int, burn_in: int, update_actor: bool
    ) -> dict[str, int]:
        """CNN images processed by one :meth:`update` on ``(batch_size, num_frames)`` frames.

        ``forward_only``: images encoded without gradient (targets, burn-in, frame-stack
        buffers); ``forward_backward``: images encoded with gradient.  Analytic, from the
        configuration; matches what :meth:`update` runs.
        """
        b, t1 = batch_size, num_frames
        s = t1 - 1
        fwd = 0
        bwd = 0
        stack_extra = self.cfg.frame_stack - 1 if self.cfg.actor == "frame-stack" else 0
        pixel_actor = self.cfg.uses_pixel_actor
        if pixel_actor:  # target actor over all frames (+ its initial buffer)
            fwd += b * (t1 + stack_extra)
        if self.cfg.uses_history_critic and not self.cfg.critic_share_actor_encoder:
            fwd += b * t1  # target critic CNN
            fwd += b * burn_in  # online critic burn-in
            bwd += b * (s - burn_in)
        if self.cfg.uses_history_critic and self.cfg.critic_share_actor_encoder and not update_actor:
            fwd += b * s  # online actor CNN, no grad, for the critic
        if pixel_actor and update_actor:
            fwd += b * burn_in
            bwd += b * (s - burn_in)
            segments = (1 if burn_in > 0 else 0) + 1
            fwd += b * stack_extra * segments
        return {"forward_only": fwd, "forward_backward": bwd}

    # ------------------------------------------------------------------ checkpoints / export
    def state_dict(self) -> dict[str, Any]:
        """Networks, targets, optimisers, normalisers, counters, config and obs spec.

        The generator is not included (it belongs to the caller).
        """
        return {
            "format": CHECKPOINT_FORMAT,
            "config": self.cfg.to_dict(),
            "obs_spec": self.obs_spec.to_dict(),
            "actor": self.actor.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "aux_head": None if self.aux_head is None else self.aux_head.state_dict(),
            "normalizers": self.normalizers.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "num_updates": self.num_updates,
            "num_actor_updates": self.num_actor_updates,
        }

    def load_state_dict(self, d: Mapping[str, Any], strict_config: bool = True) -> None:
        """Restore :meth:`state_dict` output.

        With ``strict_config`` (default) every config field must match, otherwise
        ``ValueError`` lists the differing fields (a field the checkpoint predates counts as its
        default); with ``strict_config=False`` only the tensors have to fit (e.g. to resume with a
        different learning rate).
        """
        if d.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"checkpoint format {d.get('format')!r} is not {CHECKPOINT_FORMAT}")
        if ObsSpec.from_dict(d["obs_spec"]) != self.obs_spec:
            raise ValueError(f"checkpoint obs_spec {d['obs_spec']} != agent's {self.obs_spec.to_dict()}")
        if strict_config:
            mine = self.cfg.to_dict()
            theirs = AgentConfig.from_dict(d["config"]).to_dict()
            diff = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
            if diff:
                raise ValueError(f"checkpoint config differs in fields {diff}; pass strict_config=False to ignore")
        self.actor.load_state_dict(d["actor"])
        self.actor_target.load_state_dict(d["actor_target"])
        self.critic.load_state_dict(d["critic"])
        self.critic_target.load_state_dict(d["critic_target"])
        if self.aux_head is not None:
            if d["aux_head"] is None:
                raise ValueError("checkpoint has no aux_head but this agent uses one")
            self.aux_head.load_state_dict(d["aux_head"])
        self.normalizers.load_state_dict(d["normalizers"])
        self.actor_opt.load_state_dict(d["actor_opt"])
        self.critic_opt.load_state_dict(d["critic_opt"])
        self.num_updates = int(d["num_updates"])
        self.num_actor_updates = int(d["num_actor_updates"])

    def actor_for_export(self, weights: str = "online") -> ExportedPixelActor:
        """A standalone copy of the pixel actor (``weights``: online or target) with its normalisers,
        in eval mode.

        ``forward(image uint8 (B, H, W, 3), proprio (B, P), desired_goal (B, G),
        prev_action (B, A), hidden, first bool (B,)) -> (action (B, A), hidden)``; start
        from ``agent.initial_hidden(B).actor``.  Traceable with ``torch.jit.trace``.
        Raises ``ValueError`` for actor ``"state"`` (privileged, not deployable).
        """
        actor = self._actor_weights(weights)
        if not self.cfg.uses_pixel_actor:
            raise ValueError(
                f"actor {self.cfg.actor!r} reads privileged state and cannot be exported; "
                "exportable actors: ('recurrent', 'frame-stack')"
            )
        exported = ExportedPixelActor(
            set_encoder_precision(copy.deepcopy(actor), "float32"),  # type: ignore[arg-type]
            copy.deepcopy(self.proprio_norm),
            copy.deepcopy(self.goal_norm),
        )
        exported.requires_grad_(False)
        return exported.cpu().eval()  # a robot computer runs it on its CPU, whatever trained it
