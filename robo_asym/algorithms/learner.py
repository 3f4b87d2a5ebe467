r"""The TD3 / DDPG learner: critics, their targets, the optimisers and the update rules.

:class:`Learner` trains an :class:`~robo_asym.algorithms.policy.ActorPolicy` it is given (DrQ-v2's
shape: ``update_critic``, ``update_actor`` and ``update``, each returning metrics); the TD target
and the losses are the small pure functions below.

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
    L_aux = sum_t m'_t ||W z_t + b - norm(p_t)||^2 / (3 sum_t m'_t)   (pixel actors; p_t: block_position)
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
``update(batch, update_actor=(i % policy_delay == 0))``; targets are soft-updated with
the actor, as in TD3 (every update for DDPG).

DrQ random shifts (Kostrikov et al. 2020) are applied once to the batch's images, one shift
per sequence shared along time, and all networks (online and target) see the same shifted
frames; ``act`` never augments.  ``aug_rotate_deg`` / ``aug_zoom`` / ``aug_tilt_deg`` add a random rotation,
zoom and pan/tilt before the shift, drawn the same way, and ``aug_colour_jitter`` a photometric jitter after it
(:func:`weak_augment`).  Draws from the generator in one update, in order: the rotation, zoom and tilt (only when
configured), the random shift, the colour jitter (only when configured), the random convolution, the target
smoothing noise.  "Shift-only" frames below are these weakly augmented frames, jitter included.

Strong augmentation (``strong_aug_mode``)
-----------------------------------------
``"all"``: the random convolution (Lee et al. 2020) follows the shift in the batch every network
reads, targets included.  ``"svea"`` (Hansen, Su & Wang 2021, SVEA): the targets read the
shift-only frames ``x``; the online networks read ``[x; conv(x)]``, the frames ``0..S-1`` of both
views concatenated along the batch (``2B`` rows, one forward pass), and each online loss is the
weighted sum over the views with ``alpha = svea_alpha`` (shift only) and ``beta = svea_beta``
(recoloured), against the same shift-only target ``y``::

    L_mu^svea = alpha * L_mu(x) + beta * L_mu(conv(x))            (likewise L_aux, L_bc)
    L_Q^svea  = alpha * L_Q(x)  + beta * L_Q(conv(x))             (history critics)

implemented as the losses above over the ``2B`` rows with the mask ``[alpha m; beta m]`` and the
one-view count ``sum_t m_t``.  A state critic reads no image: it trains on the ``B`` rows once,
and only the actor's terms see both views (``Q_1(s_t, g, mu(x_t))`` and ``Q_1(s_t, g, mu(conv(x_t)))``).
The convolution is drawn in every update, in the order above; it is computed only when an online
network reads images (so not in a state critic's critic-only update).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor, nn

from robo_asym.algorithms.config import AgentConfig
from robo_asym.algorithms.policy import ActorPolicy, frozen_copy, polyak_update_, randn
from robo_asym.algorithms.unroll import unroll, unroll_images
from robo_asym.networks import (
    CRITIC_READS,
    ActorOutput,
    Critic,
    HistoryEncoder,
    SequenceInputs,
    apply_random_conv,
    colour_jitter,
    draw_random_conv,
    init_weights_,
    random_affine,
    random_conv,
    random_shift,
    set_encoder_precision,
)
from robo_asym.specs import ACHIEVED_GOAL, DESIRED_GOAL, IMAGE, PERCEPT, PROPRIO, STATE, block_position


def weak_augment(image: Tensor, cfg: AgentConfig, generator: torch.Generator) -> Tensor:
    """The augmentation every trained image gets with ``cfg.augment``: the random rotation, zoom and tilt
    (``aug_rotate_deg``, ``aug_zoom``, ``aug_tilt_deg``; no draws when all are 0), then the DrQ shift
    (``aug_pad``), then the colour jitter (``aug_colour_jitter``; no draws at 0).
    Returns ``image`` unchanged without ``cfg.augment``. The learner, the distiller and the perception probe
    call it."""
    if not cfg.augment:
        return image
    image = random_affine(image, cfg.aug_rotate_deg, cfg.aug_zoom, generator, cfg.aug_tilt_deg)
    return colour_jitter(random_shift(image, cfg.aug_pad, generator), cfg.aug_colour_jitter, generator)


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


def validate_batch(tb: TorchBatch, action_dim: int) -> tuple[int, int, int]:
    """``(B, S, burn_in)`` of a batch, or ``ValueError`` naming the first malformed field.

    ``burn_in`` is the first column with a ``train_mask`` entry.
    """
    if tb.is_first.dim() != 2:
        raise ValueError(f"is_first must be (B, S+1), got {tuple(tb.is_first.shape)}")
    b, t1 = tb.is_first.shape
    s = t1 - 1
    if s < 1:
        raise ValueError(f"need at least 2 frames per sequence, got S+1={t1}")
    expect = {
        "action": (tb.action, (b, s, action_dim)),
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


# ----------------------------------------------------------------------------- pure functions


def masked_mean(x: Tensor, mask: Tensor, count: Tensor) -> Tensor:
    """``sum(x * m) / count`` (``count`` is the caller's ``sum(m)``, clamped to >= 1)."""
    return (x * mask).sum() / count


def training_mask(train_mask: Tensor, valid: Tensor, is_first: Tensor) -> Tensor:
    """``m_t = train_mask_t & valid_t & valid_{t+1} & ~is_first_{t+1}``: float ``(B, S)``.

    A transition trains only inside the sampled window, between two real frames of one episode.
    """
    s = train_mask.shape[1]
    return (train_mask & valid[:, :s] & valid[:, 1:] & ~is_first[:, 1:]).float()


def smoothed_target_action(action: Tensor, eps: Tensor, sigma: float, noise_clip: float) -> Tensor:
    """TD3 target policy smoothing: ``clip(a + clip(sigma * eps, -c, c), -1, 1)``, ``eps ~ N(0, 1)``."""
    noise = (eps * sigma).clamp(-noise_clip, noise_clip)
    return (action + noise).clamp(-1.0, 1.0)


def td_target(reward: Tensor, next_q: Tensor, gamma: float, clip: bool) -> Tensor:
    """``y_t = r_t + gamma * min_j Qbar_j(., a'_{t+1})``, clipped to ``[-1/(1-gamma), 0]`` if ``clip``.

    ``reward`` ``(B, S)``, ``next_q`` ``(B, S, num_q)`` -> ``(B, S)``.  No ``1 - done``: episodes
    end only by time limit.
    """
    target = reward + gamma * next_q.min(dim=-1).values
    if clip:
        target = target.clamp(-1.0 / (1.0 - gamma), 0.0)
    return target


def critic_loss(q: Tensor, target: Tensor, mask: Tensor, count: Tensor) -> Tensor:
    """``L_Q = sum_j sum_t m_t (Q_j - y_t)^2 / sum_t m_t`` for ``q`` ``(B, S, num_q)``, ``target`` ``(B, S)``."""
    loss = masked_mean((q[..., 0] - target) ** 2, mask, count)
    for j in range(1, q.shape[-1]):
        loss = loss + masked_mean((q[..., j] - target) ** 2, mask, count)
    return loss


def actor_loss(q_pi: Tensor, pi: Tensor, mask: Tensor, count: Tensor, action_l2: float) -> Tensor:
    """``L_mu = -sum_t m_t Q_1(c_t, g, pi_t) / sum_t m_t + lambda_a * sum_t m_t ||pi_t||^2 / (A sum_t m_t)``.

    ``q_pi`` ``(B, S)``, ``pi`` ``(B, S, A)``.
    """
    return -masked_mean(q_pi, mask, count) + action_l2 * masked_mean(pi.pow(2).mean(dim=-1), mask, count)


def aux_loss(prediction: Tensor, target: Tensor, mask: Tensor, count: Tensor | None = None) -> Tensor:
    """``L_aux = sum_t m'_t ||pred_t - target_t||^2 / (G sum_t m'_t)`` for ``(B, S, G)`` inputs.

    ``count``: the denominator's ``sum_t m'_t`` if not ``mask``'s own (clamped to >= 1).
    """
    err = (prediction - target).pow(2).mean(dim=-1)
    return masked_mean(err, mask, mask.sum().clamp_min(1.0) if count is None else count)


@torch.no_grad()
def aux_error_cm(prediction: Tensor, goal: Tensor, norm: nn.Module, mask: Tensor, count: Tensor) -> Tensor:
    """The auxiliary head's error in the world: ``100 * sum_t m_t ||pred_t * sigma + mu - g_t|| / count``
    (cm), with ``(mu, sigma)`` the goal normaliser's. It says how far from the block the actor's image
    features place it (``pred`` is normalised; ``g`` the raw :func:`~robo_asym.specs.block_position`). A metric,
    not a loss."""
    world = prediction.float() * norm.std_f32 + norm.mean_f32
    return 100.0 * masked_mean((world - goal.float()).norm(dim=-1), mask, count)


def q_filter(demo_mask: Tensor, q_demo: Tensor, q_pi: Tensor) -> Tensor:
    """Nair et al.'s Q-filter: ``m_t d_t 1[Q_1(c_t, g, a_t) > Q_1(c_t, g, pi_t)]``, float ``(B, S)``."""
    return demo_mask * (q_demo > q_pi).float()


def bc_loss(pi: Tensor, demo_action: Tensor, keep: Tensor, demo_count: Tensor) -> Tensor:
    """``L_bc = sum_t keep_t ||pi_t - a_t||^2 / (A * demo_count)``, ``demo_count = sum_t m_t d_t``."""
    return masked_mean((pi - demo_action).pow(2).mean(dim=-1), keep, demo_count)


def _same(x: Tensor) -> Tensor:
    return x


def check_finite(name: str, loss: Tensor) -> None:
    """``NonFiniteLossError(name)`` if ``loss`` is NaN or infinite."""
    if not bool(torch.isfinite(loss).item()):
        raise NonFiniteLossError(name, float(loss.item()))


# ----------------------------------------------------------------------------- the learner


class PreparedBatch(NamedTuple):
    """What every step of one update reads: the batch, its network inputs and its training mask."""

    batch: TorchBatch
    seq: SequenceInputs  # (B, S+1) frames, images augmented ("svea": shifted only); the targets read it
    mask: Tensor  # (B, S) float m_t
    count: Tensor  # sum_t m_t, clamped to >= 1
    burn_in: int
    steps: int  # S
    # What the online networks read: ``seq``, or ("svea") (V*B, S) frames, one block of rows per view
    # (None: not built, as no online network reads images in this update).
    online: SequenceInputs | None
    view_weights: tuple[float, ...] = ()  # "svea": (alpha, beta), each view's loss weight; () = the one view ``seq``

    def online_inputs(self) -> SequenceInputs:
        """:attr:`online`, which the update must have asked :meth:`Learner.prepare_batch` for."""
        if self.online is None:
            raise RuntimeError("prepare_batch(online_views=False) built no online inputs")
        return self.online

    def tile(self, x: Tensor) -> Tensor:
        """``x`` ``(B, ...)`` repeated for every view of :attr:`online` (itself with one view)."""
        return torch.cat([x] * len(self.view_weights)) if self.view_weights else x

    def weigh(self, mask: Tensor) -> Tensor:
        """A ``(B, ...)`` mask as the online rows' weights: one copy per view times its weight."""
        return torch.cat([w * mask for w in self.view_weights]) if self.view_weights else mask


class CriticInputs(NamedTuple):
    """A critic's inputs besides the action over ``(B, T)`` steps: ``c_t``, ``s_t``, ``g``."""

    history: Tensor | None  # (B, T, H) history features (history kinds)
    state: Tensor | None  # (B, T, D) normalised state (state kinds)
    goal: Tensor  # (B, T, G) normalised goal


class Learner:
    """TD3/DDPG updates of an :class:`ActorPolicy` with an asymmetric critic of ``cfg.critic`` kind.

    Args:
        cfg: hyper-parameters and kinds (the same config the policy was built from).
        policy: the policy to train; its generator is the learner's only source of randomness
            (initialisation, augmentation, target noise).
    """

    def __init__(self, cfg: AgentConfig, policy: ActorPolicy) -> None:
        if cfg.reads_images and cfg.uses_history_critic and policy.obs_spec.image_shape is None:
            raise ValueError(
                f"critic {cfg.critic!r} needs images but obs_spec.image_shape is None; "
                "use critic='state' for state-only environments (or a percept actor, whose history critic "
                "reads obs['percept'])"
            )
        self.cfg = cfg
        self.policy = policy
        self.num_q = 2 if cfg.algo == "td3" else 1
        self.policy_delay = cfg.policy_delay if cfg.algo == "td3" else 1
        self.target_noise = cfg.target_noise if cfg.algo == "td3" else 0.0
        self.uses_aux = policy.actor.reads_image and cfg.aux_weight > 0
        # A history critic reads what the actor perceives: images, or percept beside a percept actor.
        self.needs_images = cfg.reads_images
        self.needs_percept = policy.actor.reads_percept
        self.needs_state = policy.actor.reads_state or CRITIC_READS[cfg.critic].state
        self.num_updates = 0
        self.num_actor_updates = 0
        with torch.random.fork_rng(devices=[]):  # as in ActorPolicy: no global RNG draw survives
            self.critic, self.aux_head = self._build()
        for module in (self.critic, self.aux_head):
            if module is not None:
                init_weights_(module, policy.generator)
        self.critic_target: Critic = frozen_copy(self.critic)  # type: ignore[assignment]
        actor_params = policy.trainable_actor_parameters()
        if self.aux_head is not None:
            actor_params += list(self.aux_head.parameters())
        self.actor_opt = torch.optim.Adam(actor_params, lr=cfg.actor_lr, eps=cfg.adam_eps)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr, eps=cfg.adam_eps)

    def _build(self) -> tuple[Critic, nn.Linear | None]:
        cfg, spec, device = self.cfg, self.policy.obs_spec, self.policy.device
        history: HistoryEncoder | None = None
        if CRITIC_READS[cfg.critic].history:
            percept = self.policy.actor.reads_percept  # then c_t reads percept_t where the CNN's z_t would be
            history = HistoryEncoder(
                None if cfg.critic_share_actor_encoder or percept else spec.image_shape,
                spec.proprio_dim, spec.action_dim, core=cfg.core, rnn_hidden_dim=cfg.rnn_hidden_dim,
                encoder_channels=cfg.encoder_channels, encoder_strides=cfg.encoder_strides,
                feature_dim=spec.percept_dim if percept else cfg.feature_dim, encoder_head=cfg.encoder_head,
            )
        critic = Critic(cfg.critic, self.num_q, spec.state_dim, spec.goal_dim, spec.action_dim, cfg.mlp_hidden, history)
        critic.to(device)
        set_encoder_precision(critic, cfg.encoder_precision)
        aux_head = nn.Linear(cfg.feature_dim, spec.goal_dim).to(device) if self.uses_aux else None
        return critic, aux_head

    # ------------------------------------------------------------------ inputs
    def prepare_sequence(
        self, obs: Mapping[str, Tensor], action: Tensor, is_first: Tensor, augment: bool
    ) -> SequenceInputs:
        """The inputs every network reads over ``(B, T+1)`` frames given ``(B, T)`` actions.

        ``prev_action`` is ``a_{t-1}`` (zero at ``t = 0``) and column 0 is an episode start.
        With ``augment``, images get :func:`weak_augment` (rotation, zoom and tilt when configured, then the
        DrQ shift, then the colour jitter when configured) and, with ``strong_aug_mode="all"``, the random
        convolution (in that order; "svea" convolves a copy in :meth:`svea_views`).
        """
        cfg = self.cfg
        picked = {PROPRIO: obs[PROPRIO], DESIRED_GOAL: obs[DESIRED_GOAL]}
        if self.needs_images:
            image = obs.get(IMAGE)
            if image is None:
                raise ValueError("this agent's networks need obs['image'] (B, S+1, H, W, 3)")
            if augment:
                image = weak_augment(image, cfg, self.policy.generator)
            if augment and cfg.random_conv > 0 and cfg.strong_aug_mode == "all":
                image = random_conv(image, cfg.random_conv, self.policy.generator)
            picked[IMAGE] = image
        if self.needs_percept:
            if PERCEPT not in obs:
                raise ValueError("this agent's networks need obs['percept'] (B, S+1, Dp): obs_mode='percept'")
            picked[PERCEPT] = obs[PERCEPT]
        if self.needs_state:
            if STATE not in obs:
                raise ValueError(f"this agent (actor {cfg.actor!r}, critic {cfg.critic!r}) needs obs['state']")
            picked[STATE] = obs[STATE]
        b = action.shape[0]
        prev = torch.cat([action.new_zeros(b, 1, action.shape[-1]), action], dim=1)
        first = is_first.clone()
        first[:, 0] = True
        return self.policy.sequence_inputs(picked, prev, first)

    def prepare_batch(self, batch: Any, online_views: bool = True) -> PreparedBatch:
        """Validate a replay batch (``HerBatch`` or :class:`TorchBatch`), augment it, build its mask.

        ``online_views=False``: an update whose online networks read no image ("svea" then skips
        the random convolution's work, not its draws).
        """
        tb = batch if isinstance(batch, TorchBatch) else batch_to_torch(batch, self.policy.device)
        b, s, burn_in = validate_batch(tb, self.policy.obs_spec.action_dim)
        seq = self.prepare_sequence(tb.obs, tb.action, tb.is_first, augment=True)
        online: SequenceInputs | None = seq
        weights: tuple[float, ...] = ()
        if self.cfg.strong_aug_mode == "svea":
            draws = draw_random_conv(b, self.cfg.random_conv, self.policy.generator)  # every update: same order
            online = self.svea_views(seq, s, draws) if online_views else None
            weights = (self.cfg.svea_alpha, self.cfg.svea_beta)
        mask = training_mask(tb.train_mask, tb.valid, tb.is_first)
        return PreparedBatch(tb, seq, mask, mask.sum().clamp_min(1.0), burn_in, s, online, weights)

    def svea_views(self, seq: SequenceInputs, steps: int, draws: tuple[Tensor, Tensor]) -> SequenceInputs:
        """SVEA's online inputs: frames ``[0, steps)`` of ``seq`` (shifted only), then the same frames
        through the random convolution of ``draws`` (:func:`~robo_asym.networks.draw_random_conv`),
        concatenated along the batch: ``(2B, steps)``."""
        clean = seq.window(0, steps)
        if clean.image is None:
            raise ValueError("strong_aug_mode='svea' needs obs['image']")
        strong = apply_random_conv(clean.image, *draws)
        views = {name: None if x is None else torch.cat([x, x]) for name, x in clean._asdict().items() if name != IMAGE}
        return SequenceInputs(image=torch.cat([clean.image, strong]), **views)

    def _critic_pixels(self, seq: SequenceInputs, online: bool, actor_features: Tensor | None, stop: int) -> Tensor:
        """What the (online or target) history encoder reads: images, shared actor features, or percept."""
        if self.needs_percept:
            if seq.percept is None:
                raise ValueError("obs['percept'] is required by this agent configuration but missing")
            return seq.percept[:, :stop]
        if seq.image is None:
            raise ValueError("obs['image'] is required by this agent configuration but missing")
        if not self.cfg.critic_share_actor_encoder:
            return seq.image
        if actor_features is not None:
            return actor_features.detach()
        actor = self.policy.actor if online else self.policy.actor_target
        with torch.no_grad():
            return actor.encoder(seq.image[:, :stop])  # type: ignore[operator]

    def critic_inputs(
        self, seq: SequenceInputs, online: bool, actor_features: Tensor | None, stop: int, grad_from: int
    ) -> CriticInputs:
        """The (online or target) critic's inputs over frames ``[0, stop)``; history unrolled with burn-in."""
        critic = self.critic if online else self.critic_target
        history = None
        encoder = critic.history
        if encoder is not None:
            pixels = self._critic_pixels(seq, online, actor_features, stop)

            def run(start: int, end: int, state: tuple[Tensor, ...]) -> tuple[Tensor, tuple[Tensor, ...]]:
                w = seq.window(start, end)
                return encoder(pixels[:, start:end], w.proprio, w.prev_action, state, w.first)

            outs = unroll(run, encoder.initial_state(seq.first.shape[0], self.policy.device), stop, grad_from)
            history = torch.cat(outs, dim=1)
        state = seq.state[:, :stop] if critic.uses_state and seq.state is not None else None
        return CriticInputs(history, state, seq.goal[:, :stop])

    # ------------------------------------------------------------------ update steps
    @torch.no_grad()
    def target_values(self, prep: PreparedBatch) -> Tensor:
        """TD targets ``y`` ``(B, S)``: target actor and target critic over all ``S+1`` frames."""
        policy, seq, s = self.policy, prep.seq, prep.steps
        target_out = policy.unroll(policy.actor_target, seq, s + 1, grad_from=s + 1)
        next_action = target_out.action[:, 1:]
        if self.target_noise > 0:
            eps = randn(policy.generator, tuple(next_action.shape), policy.device)
            next_action = smoothed_target_action(next_action, eps, self.target_noise, self.cfg.target_noise_clip)
        nxt = self.critic_inputs(seq, online=False, actor_features=target_out.features, stop=s + 1, grad_from=s + 1)
        next_q = self.critic_target(*(None if x is None else x[:, 1:] for x in nxt), next_action)
        return td_target(prep.batch.reward, next_q, self.cfg.gamma, self.cfg.clip_target)

    def update_critic(
        self, prep: PreparedBatch, target: Tensor, actor_out: ActorOutput | None = None
    ) -> tuple[dict[str, float], CriticInputs]:
        """One critic step on ``L_Q``; the metrics and the (detached) critic inputs for the actor step.

        ``actor_out``: this update's online actor unroll, whose image features a shared-encoder
        critic reads.
        """
        feats = None if actor_out is None else actor_out.features
        reads_images = self.critic.history is not None  # "svea": an image critic trains on every view
        seq = prep.online_inputs() if reads_images else prep.seq
        inputs = self.critic_inputs(seq, True, feats, stop=prep.steps, grad_from=prep.burn_in)
        tile = prep.tile if reads_images else _same
        q = self.critic(*inputs, tile(prep.batch.action))  # (V*B, S, num_q)
        loss = critic_loss(q, tile(target), prep.weigh(prep.mask) if reads_images else prep.mask, prep.count)
        check_finite("losses/critic", loss)
        self._step(self.critic_opt, loss)
        b = prep.mask.shape[0]  # the values are reported on the first (shift-only) view
        metrics = {
            "losses/critic": float(loss.item()),
            "values/q_mean": float(masked_mean(q[:b, :, 0].detach(), prep.mask, prep.count).item()),
            "values/target_mean": float(masked_mean(target, prep.mask, prep.count).item()),
        }
        history = None if inputs.history is None else inputs.history.detach()
        inputs = inputs._replace(history=history)
        if not reads_images:  # the actor's loss reads the one-view state critic's inputs on every view
            inputs = CriticInputs(*(None if x is None else prep.tile(x) for x in inputs))
        return metrics, inputs

    def update_actor(self, prep: PreparedBatch, actor_out: ActorOutput, critic_in: CriticInputs) -> dict[str, float]:
        """One actor (+ auxiliary head) step on ``L_mu + aux_weight L_aux + bc_weight L_bc``, then
        the Polyak update of both targets."""
        cfg = self.cfg
        pi = actor_out.action  # (V*B, S, A)
        q_pi = self.critic(*critic_in, pi)[..., 0]
        loss = actor_loss(q_pi, pi, prep.weigh(prep.mask), prep.count, cfg.action_l2)
        check_finite("losses/actor", loss)
        total = loss
        metrics: dict[str, float] = {}
        if self.aux_head is not None and actor_out.features is not None:
            aux, aux_cm = self._aux_loss(prep, self.aux_head, actor_out.features)
            total = total + cfg.aux_weight * aux
            metrics["losses/aux"] = float(aux.item())
            metrics["aux/block_error_cm"] = float(aux_cm.item())
        demo = prep.batch.demo
        if cfg.bc_weight > 0 and demo is not None and bool(demo.any()):
            bc, bc_metrics = self._bc_loss(prep, demo, pi, q_pi, critic_in)
            total = total + cfg.bc_weight * bc
            metrics.update(bc_metrics)
        self._step(self.actor_opt, total)
        self.soft_update_targets()
        self.num_actor_updates += 1
        metrics["losses/actor"] = float(loss.item())
        return metrics

    def _aux_loss(self, prep: PreparedBatch, head: nn.Linear, features: Tensor) -> tuple[Tensor, Tensor]:
        """``L_aux`` and the head's error in cm (:func:`aux_error_cm`) on the batch."""
        tb, s = prep.batch, prep.steps
        if ACHIEVED_GOAL not in tb.obs or STATE not in tb.obs:
            raise ValueError("the auxiliary loss needs obs['achieved_goal'] and obs['state']; set aux_weight=0 "
                             "to disable")
        aux_mask = (tb.train_mask & tb.valid[:, :s]).float()
        goal = prep.tile(block_position(tb.obs[ACHIEVED_GOAL], tb.obs[STATE])[:, :s])
        prediction = head(features)
        weights, count = prep.weigh(aux_mask), aux_mask.sum().clamp_min(1.0)
        loss = aux_loss(prediction, self.policy.goal_norm(goal), weights, count)
        check_finite("losses/aux", loss)
        return loss, aux_error_cm(prediction, goal, self.policy.goal_norm, weights, count)

    def _bc_loss(
        self, prep: PreparedBatch, demo: Tensor, pi: Tensor, q_pi: Tensor, critic_in: CriticInputs
    ) -> tuple[Tensor, dict[str, float]]:
        demo_steps = prep.mask * demo[:, None].float()
        demo_count = demo_steps.sum().clamp_min(1.0)  # of one view
        demo_mask = prep.weigh(demo_steps)
        demo_action = prep.tile(prep.batch.action)
        keep = demo_mask
        metrics: dict[str, float] = {}
        if self.cfg.bc_q_filter:  # both values from the critic as it is now (after its step)
            with torch.no_grad():
                q_demo = self.critic(*critic_in, demo_action)[..., 0]
            keep = q_filter(demo_mask, q_demo, q_pi.detach())
            # The (view-weighted) share of demonstration steps kept; 0 where there are none.
            metrics["bc/q_filter_pass"] = float((keep.sum() / demo_mask.sum().clamp_min(1e-12)).item())
        loss = bc_loss(pi, demo_action, keep, demo_count)
        check_finite("losses/bc", loss)
        metrics["losses/bc"] = float(loss.item())
        return loss, metrics

    def _step(self, opt: torch.optim.Optimizer, loss: Tensor) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.grad_clip_norm is not None:
            params = [p for group in opt.param_groups for p in group["params"]]
            nn.utils.clip_grad_norm_(params, self.cfg.grad_clip_norm)
        opt.step()

    def soft_update_targets(self) -> None:
        """``theta_bar <- (1 - tau) theta_bar + tau theta`` for the target actor and target critic."""
        self.policy.soft_update_target(self.cfg.tau)
        polyak_update_(self.critic_target, self.critic, self.cfg.tau)

    def update(self, batch: Any, update_actor: bool, actor_frozen: bool = False) -> dict[str, float]:
        """One critic update, plus an actor update and target soft-update if ``update_actor``.

        ``actor_frozen`` (a critic warm-up, TrainConfig.critic_warmup_updates): the actor, its auxiliary
        head and the target actor stay as they are, and on ``update_actor`` steps only the target critic
        follows, so the critic learns the value of the actor it starts from before that actor moves.

        ``batch``: a replay ``HerBatch`` (numpy) or a :class:`TorchBatch`.  Returns metrics
        ``losses/critic``, ``values/q_mean``, ``values/target_mean``, and, when the actor
        was updated, ``losses/actor`` and ``losses/aux`` (the latter for pixel actors with
        ``aux_weight > 0``), and ``losses/bc`` / ``bc/q_filter_pass`` when ``bc_weight > 0``
        and the batch holds demonstration steps; plus ``perf/encoder_images_fwd`` / ``perf/encoder_images_fwd_bwd``.
        With ``strong_aug_mode="svea"`` the online losses are the views' weighted sums and
        ``values/q_mean`` is the shift-only view's.
        Raises :class:`NonFiniteLossError` before stepping an optimiser on a NaN/inf loss.
        """
        step_actor = update_actor and not actor_frozen
        prep = self.prepare_batch(batch, online_views=step_actor or self.critic.history is not None)
        target = self.target_values(prep)
        # The online actor runs before the critic step: a shared-encoder critic reads its features.
        actor_out = None
        if step_actor:
            actor_out = self.policy.unroll(self.policy.actor, prep.online_inputs(), prep.steps, prep.burn_in)
        metrics, critic_in = self.update_critic(prep, target, actor_out)
        if actor_out is not None:
            metrics.update(self.update_actor(prep, actor_out, critic_in))
        elif update_actor:  # frozen actor: the critic's target keeps its schedule
            polyak_update_(self.critic_target, self.critic, self.cfg.tau)
        self.num_updates += 1
        images = self.encoder_images_per_update(prep.mask.shape[0], prep.steps + 1, prep.burn_in, step_actor)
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
        device = self.policy.device
        obs = {
            k: torch.as_tensor(np.asarray(v)).to(device, torch.uint8 if k == IMAGE else torch.float32)
            for k, v in obs_seq.items()
        }
        act = torch.as_tensor(np.asarray(actions), dtype=torch.float32, device=device)
        if act.dim() != 3 or act.shape[0] != 1:
            raise ValueError(f"actions must be (1, T, A), got {tuple(act.shape)}")
        t = act.shape[1]
        is_first = torch.zeros(1, t + 1, dtype=torch.bool, device=device)
        is_first[:, 0] = True
        seq = self.prepare_sequence(obs, act, is_first, augment=False)
        q = self.critic(*self.critic_inputs(seq, online=True, actor_features=None, stop=t, grad_from=0), act)
        return q[0, :, 0].cpu().numpy().astype(np.float32)

    def encoder_images_per_update(
        self, batch_size: int, num_frames: int, burn_in: int, update_actor: bool
    ) -> dict[str, int]:
        """CNN images processed by one :meth:`update` on ``(batch_size, num_frames)`` frames.

        ``forward_only``: images encoded without gradient (targets, burn-in, frame-stack
        buffers); ``forward_backward``: images encoded with gradient.  Analytic, from the
        networks' kinds and the unroll windows (:func:`robo_asym.algorithms.unroll.unroll_images`);
        with ``strong_aug_mode="svea"`` the online networks encode both views (``2 * batch_size`` rows).
        """
        b, t1 = batch_size, num_frames
        s = t1 - 1
        online_b = b * (2 if self.cfg.strong_aug_mode == "svea" else 1)
        counts = [(0, 0)]
        actor = self.policy.actor
        if actor.reads_image:  # target actor over all frames, online actor with burn-in
            counts.append(unroll_images(b, t1, t1, False, actor.buffered_frames))
            if update_actor:
                counts.append(unroll_images(online_b, s, burn_in, not self.cfg.freeze_encoder,
                                            actor.buffered_frames))
        history = self.critic.history
        if history is not None and history.owns_encoder:  # target critic CNN, online critic with burn-in
            counts += [unroll_images(b, t1, t1, False), unroll_images(online_b, s, burn_in, True)]
        elif history is not None and actor.reads_image and not update_actor:
            counts.append((online_b * s, 0))  # the online actor's CNN, without gradient, for the critic
        return {"forward_only": sum(f for f, _ in counts), "forward_backward": sum(g for _, g in counts)}

    # ------------------------------------------------------------------ precision / checkpoints
    def use_encoder_precision(self, precision: str) -> None:
        """Run the critics' conv stacks (online and target) in ``precision`` from now on."""
        for module in (self.critic, self.critic_target):
            set_encoder_precision(module, precision)  # type: ignore[arg-type]
        self.cfg = dataclasses.replace(self.cfg, encoder_precision=precision)  # type: ignore[arg-type]

    def num_parameters(self) -> dict[str, int]:
        """Trainable parameter counts of the ``critic`` and the ``aux_head``."""
        return {
            "critic": sum(p.numel() for p in self.critic.parameters()),
            "aux_head": sum(p.numel() for p in self.aux_head.parameters()) if self.aux_head is not None else 0,
        }

    def state_dict(self) -> dict[str, Any]:
        """Critics, auxiliary head, both optimisers and the update counters."""
        return {
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "aux_head": None if self.aux_head is None else self.aux_head.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "num_updates": self.num_updates,
            "num_actor_updates": self.num_actor_updates,
        }

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict` output (extra keys, e.g. a whole agent checkpoint's, are ignored)."""
        self.critic.load_state_dict(d["critic"])
        self.critic_target.load_state_dict(d["critic_target"])
        if self.aux_head is not None:
            if d["aux_head"] is None:
                raise ValueError("checkpoint has no aux_head but this agent uses one")
            self.aux_head.load_state_dict(d["aux_head"])
        self.actor_opt.load_state_dict(d["actor_opt"])
        self.critic_opt.load_state_dict(d["critic_opt"])
        self.num_updates = int(d["num_updates"])
        self.num_actor_updates = int(d["num_actor_updates"])
