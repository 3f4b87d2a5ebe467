"""Agent configuration: one frozen dataclass, every field documented (CleanRL style).

Kinds are configuration, not code copies: ``actor`` x ``critic`` x ``algo`` selects the
networks and the update rule of :class:`robo_asym.algorithms.td3.AsymmetricAgent`.
Checks that depend only on the config run in ``__post_init__``; checks that need the
observation spec (e.g. a pixel actor needs images) run in the agent's constructor.

The network kinds (:data:`ACTOR_KINDS`, :data:`CRITIC_KINDS`, :data:`CORE_KINDS`,
:data:`ENCODER_PRECISIONS`) are defined once, as ``Literal`` types in the torch-free
:mod:`robo_asym.algorithms.kinds` (which :mod:`robo_asym.networks` builds from), and re-exported here, so a
config never imports torch; the kinds of the update rule (:data:`ALGO_KINDS`), of the acting weights
(:data:`ACTOR_WEIGHTS`) and of the strong augmentation (:data:`STRONG_AUG_MODES`) are defined here.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, get_args

from robo_asym.algorithms.kinds import (
    ACTOR_KINDS,
    CORE_KINDS,
    CRITIC_KINDS,
    CRITIC_READS,
    ENCODER_HEADS,
    ENCODER_PRECISIONS,
    HISTORY_CRITIC_KINDS,
    MAX_TILT_DEG,
    PERCEPT_ACTOR_KINDS,
    PIXEL_ACTOR_KINDS,
    TILT_FOVY_DEG,
    ActorKind,
    CoreKind,
    CriticKind,
    EncoderHead,
    EncoderPrecision,
)

__all__ = [
    "ACTOR_KINDS",
    "ACTOR_WEIGHTS",
    "ALGO_KINDS",
    "CORE_KINDS",
    "CRITIC_KINDS",
    "ENCODER_PRECISIONS",
    "STRONG_AUG_MODES",
    "ActorKind",
    "ActorWeights",
    "AgentConfig",
    "AlgoKind",
    "CoreKind",
    "CriticKind",
    "EncoderPrecision",
    "StrongAugMode",
    "check_actor_weights",
]

#: Update rules: TD3 (twin critics, smoothing, delayed actor) or DDPG.
AlgoKind = Literal["td3", "ddpg"]
ALGO_KINDS: tuple[AlgoKind, ...] = get_args(AlgoKind)
#: Which actor weights act at evaluation and export: the trained ones, or their Polyak average (the
#: TD3/DDPG target actor, rate ``tau``), which is smoother than the latest update.
ActorWeights = Literal["online", "target"]
ACTOR_WEIGHTS: tuple[ActorWeights, ...] = get_args(ActorWeights)
#: Where the strong augmentation (the random convolution) goes: into every network's images, TD
#: targets included, or, as SVEA (Hansen et al. 2021), only into a second view for the online networks.
StrongAugMode = Literal["all", "svea"]
STRONG_AUG_MODES: tuple[StrongAugMode, ...] = get_args(StrongAugMode)


def check_actor_weights(weights: str) -> ActorWeights:
    """``weights`` if it names one of :data:`ACTOR_WEIGHTS`, else ``ValueError`` listing them."""
    if weights not in ACTOR_WEIGHTS:
        raise ValueError(f"unknown actor weights {weights!r}; valid: {list(ACTOR_WEIGHTS)}")
    return weights  # type: ignore[return-value]


#: AgentConfig fields that :meth:`AgentConfig.to_dict` leaves out at their defaults (see there).
OMITTED_AT_DEFAULT = ("aug_colour_jitter",)


@dataclass(frozen=True)
class AgentConfig:
    """Hyper-parameters of the asymmetric TD3/DDPG agent."""

    actor: ActorKind = "recurrent"
    """Actor kind: "recurrent" (CNN+proprio+goal+prev action -> GRU/LSTM -> MLP; deployable),
    "frame-stack" (feed-forward over the last `frame_stack` frames; deployable), "state"
    (oracle on privileged state + goal, the state-based HER upper bound; never deployable), or
    "recurrent-percept" (the recurrent actor on obs["percept"], what a perfect perception module reads off
    the image, instead of a CNN: partial observability apart from perception; its
    history critic reads percept too; not exported)."""
    critic: CriticKind = "state"
    """Critic kind: "state" Q(s,g,a) (Pinto et al. 2018; cheapest, touches no image),
    "history-state" Q(h,s,g,a) (Baisero & Amato 2022; unbiased, own history encoder), or
    "history" Q(h,g,a) (symmetric baseline, own history encoder)."""
    algo: AlgoKind = "td3"
    """Update rule: "td3" (twin critics, target policy smoothing, delayed actor, Fujimoto et al.
    2018) or "ddpg" (Pinto et al.'s config: one critic, no smoothing, policy delay 1; the
    `policy_delay`, `target_noise` and `target_noise_clip` fields are then ignored)."""
    core: CoreKind = "gru"
    """Recurrent cell of the recurrent actor and of history critics: "gru" or "lstm"."""
    frame_stack: int = 3
    """Number of frames k seen by the "frame-stack" actor (episode starts repeat the first frame)."""

    encoder_channels: int = 32
    """Channels of each 3x3 conv layer of every CNN (DrQ-v2: 32)."""
    encoder_strides: tuple[int, ...] = (2, 2, 1, 1)
    """Conv strides, one per layer (DrQ-v2 uses (2,1,1,1); (2,2,1,1) is ~3x cheaper on CPU)."""
    feature_dim: int = 64
    """Width of the CNN trunk output (Linear -> LayerNorm -> tanh)."""
    encoder_head: EncoderHead = "flatten"
    """How every CNN's last feature map enters its trunk: "flatten" (DrQ-v2) or "spatial-softmax" (Levine
    et al. 2016: the soft-argmax image position of each channel, 2 numbers per channel; robomimic's
    image default), which reads where the block and gripper are with far fewer trunk weights."""
    encoder_precision: EncoderPrecision = "float32"
    """Compute precision of every CNN's conv stack: "float32", or "bfloat16" under torch.autocast
    (weights, trunk, recurrent cores, heads and losses stay float32). Exported actors run float32."""
    rnn_hidden_dim: int = 128
    """Hidden size of every GRU/LSTM core."""
    mlp_hidden: tuple[int, ...] = (256, 256)
    """Hidden layer sizes of actor heads and of each Q head."""
    critic_share_actor_encoder: bool = False
    """History critics only: reuse the actor's CNN features (detached; target critic uses the
    target actor's) instead of an own CNN. Saves the critic's CNN backward and target forward;
    Ni et al. 2022 found separate encoders better, hence off."""
    freeze_encoder: bool = False
    """Keep the pixel actor's CNN fixed at the weights it starts from (a pretrained encoder:
    TrainConfig.init_encoder or init_actor, DistillConfig.init_encoder); only the memory and heads
    (and the auxiliary head) train. The encoder is then a fixed perception module, as with frozen
    pretrained visual representations, and each update skips its backward pass. Needs a pixel actor;
    a history critic's own CNN still trains."""

    gamma: float = 0.98
    """Discount factor (HER baselines: 0.98)."""
    tau: float = 0.005
    """Polyak rate of target networks, theta_bar <- (1 - tau) theta_bar + tau theta, applied at every
    actor (delayed) update as in TD3. HER baselines instead use 0.05 once per 40 gradient steps
    (~0.00125/step); 0.005 per 2 steps (0.0025/step) is TD3's value and in the same range."""
    actor_lr: float = 1e-3
    """Adam learning rate of the actor and the auxiliary head (HER baselines and DrQ: 1e-3; 3e-4 left
    the oracle actor unable to solve reach in 3k env steps, 1e-3 solves it)."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critic(s) and their history encoder (HER baselines and DrQ: 1e-3)."""
    adam_eps: float = 1e-8
    """Adam epsilon."""
    grad_clip_norm: float | None = None
    """If set, clip each optimiser's global gradient norm to this value."""
    policy_delay: int = 2
    """TD3: critic updates per actor (and target) update. The agent only reports it
    (`AsymmetricAgent.policy_delay`); the training loop passes `update_actor` accordingly."""
    target_noise: float = 0.2
    """TD3 target policy smoothing: std of the Gaussian added to target actions."""
    target_noise_clip: float = 0.5
    """TD3 target policy smoothing: the noise is clipped to [-c, c] before the action clip to [-1, 1]."""
    clip_target: bool = True
    """Clip TD targets to [-1/(1-gamma), 0], valid for sparse -1/0 rewards without termination
    (HER baselines' clip_return)."""
    action_l2: float = 1.0
    """Weight of the actor's action penalty mean(a^2) on the [-1, 1] (pre-scaling) actions (HER: 1.0)."""
    aux_weight: float = 1.0
    """Weight of the auxiliary loss: a linear head on the pixel actor's image features regresses the
    normalised object position (gripper for reach; specs.block_position, not achieved_goal, which on
    peek_push holds the hidden pad's offset). Unit weight: both the loss and
    the normalised target are O(1). A loss term only, never an input. Ignored for actor "state"."""
    bc_weight: float = 0.0
    """Weight of the behaviour-cloning loss on demonstration steps of the batch (Nair et al. 2018):
    mean over demo steps of mean_a (mu(x_t) - a_t)^2. 0 disables it. Needs demonstrations in the
    replay (TrainConfig.demo_episodes) and a share of them in each batch (TrainConfig.demo_fraction)."""
    bc_q_filter: bool = True
    """Nair et al.'s Q-filter: clone a demonstrated action only where Q_1(c, g, a_demo) > Q_1(c, g, mu(x)),
    so the actor stops imitating where the critic already rates its own action higher."""

    explore_noise: float = 0.2
    """Std of the Gaussian exploration noise added in `act(explore=True)` (HER: noise_eps 0.2)."""
    random_eps: float = 0.0
    """Probability of replacing an exploring action by a uniform random one (HER baselines use 0.3)."""

    augment: bool = True
    """DrQ random-shift augmentation of training images (never applied in act())."""
    aug_pad: int = 4
    """Random-shift padding in pixels (DrQ: 4 at 84x84)."""
    aug_rotate_deg: float = 0.0
    """Random rotation of training images about their centre, uniform in +-aug_rotate_deg degrees,
    one angle per sampled sequence, before the shift (with `augment`; never in act()). Aimed at a
    camera that is not where it was in training (0: off)."""
    aug_zoom: float = 0.0
    """Random zoom of training images, a factor exp(U(-aug_zoom, aug_zoom)) per sampled sequence,
    drawn with the rotation (with `augment`; never in act()). Aimed at a changed field of view or
    camera distance (0: off; 0.1 is about +-10%)."""
    aug_tilt_deg: float = 0.0
    """Random pan/tilt of training images: the homography of a camera turned about its optical centre by
    U(0, aug_tilt_deg) degrees about a random axis in the image plane, for a 45-degree field of view (the
    front camera's), one draw per sampled sequence, after the rotation and zoom and before the shift
    (with `augment`; never in act()). Aimed at a camera that looks from a slightly different direction
    (0: off; at most 30)."""
    aug_colour_jitter: float = 0.0
    """Photometric jitter of training images (robo_asym.networks.colour_jitter), one draw per sampled sequence
    after the geometric augmentation and the shift (with `augment`; never in act()): gamma and per-channel
    gains exp(U(-s/2, s/2)), brightness and contrast exp(U(-s, s)) for s = aug_colour_jitter. Aimed at light
    that is brighter, darker or of another colour than in training (0: off, no draws; at most 1)."""
    random_conv: float = 0.0
    """Probability per sampled sequence of passing its training images through a random 3x3 colour
    convolution (Lee et al. 2020; after the shift; never in act()). Aimed at unseen textures and
    hues (0: off). Where the recoloured images go is `strong_aug_mode`."""
    strong_aug_mode: StrongAugMode = "all"
    """Where the random convolution applies. "all": to the batch's images before every network, online
    and target (TD targets included). "svea" (Hansen, Su & Wang 2021, SVEA): TD targets come from the
    target networks on the shift-only images; the online actor (and an online history critic) sees
    both the shift-only view and its random-convolution copy, concatenated along the batch in one
    forward pass, and its losses are `svea_alpha` * (shift-only loss) + `svea_beta` * (recoloured
    loss), against the same shift-only targets. A state critic reads no image, so with it SVEA
    changes only the actor's losses. The online CNNs encode twice the images. Needs random_conv > 0."""
    svea_alpha: float = 0.5
    """SVEA weight of the online losses on the shift-only view (SVEA: 0.5). Used only with
    strong_aug_mode="svea"."""
    svea_beta: float = 0.5
    """SVEA weight of the online losses on the random-convolution view (SVEA: 0.5; must be > 0).
    Used only with strong_aug_mode="svea"."""

    norm_clip: float = 5.0
    """Normalised proprio/goal/state are clipped to [-norm_clip, norm_clip] (HER: 5)."""
    norm_eps: float = 0.01
    """Lower bound on the normalisers' standard deviation (HER baselines: 0.01)."""

    def __post_init__(self) -> None:
        self._check_kinds()
        # Accept lists (e.g. from YAML/JSON) but store tuples so the dataclass stays hashable.
        object.__setattr__(self, "encoder_strides", tuple(int(s) for s in self.encoder_strides))
        object.__setattr__(self, "mlp_hidden", tuple(int(h) for h in self.mlp_hidden))
        self._check_sizes()
        self._check_rates()
        self._check_encoder_sharing()
        self._check_strong_aug()

    def _check_kinds(self) -> None:
        kinds: dict[str, tuple[str, ...]] = {
            "actor": ACTOR_KINDS,
            "critic": CRITIC_KINDS,
            "algo": ALGO_KINDS,
            "core": CORE_KINDS,
            "encoder_precision": ENCODER_PRECISIONS,
            "encoder_head": ENCODER_HEADS,
            "strong_aug_mode": STRONG_AUG_MODES,
        }
        for field, valid in kinds.items():
            value = getattr(self, field)
            if value not in valid:
                raise ValueError(f"AgentConfig.{field}={value!r} is unknown; choose one of {valid}")

    def _check_sizes(self) -> None:
        positive_ints = {
            "frame_stack": self.frame_stack,
            "encoder_channels": self.encoder_channels,
            "feature_dim": self.feature_dim,
            "rnn_hidden_dim": self.rnn_hidden_dim,
            "policy_delay": self.policy_delay,
        }
        for name, v in positive_ints.items():
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"AgentConfig.{name} must be an integer >= 1, got {v!r}")
        if len(self.encoder_strides) == 0 or any(s not in (1, 2) for s in self.encoder_strides):
            raise ValueError("AgentConfig.encoder_strides must be a non-empty tuple of 1s and 2s, "
                             f"got {self.encoder_strides}")
        if any(h < 1 for h in self.mlp_hidden):
            raise ValueError(f"AgentConfig.mlp_hidden sizes must be >= 1, got {self.mlp_hidden}")
        if not isinstance(self.aug_pad, int) or self.aug_pad < 0:
            raise ValueError(f"AgentConfig.aug_pad must be an integer >= 0, got {self.aug_pad!r}")
        if not 0.0 <= self.aug_rotate_deg <= 45.0:
            raise ValueError(f"AgentConfig.aug_rotate_deg must be in [0, 45] degrees, got {self.aug_rotate_deg!r}")
        if not 0.0 <= self.aug_zoom <= 0.5:
            raise ValueError(f"AgentConfig.aug_zoom must be in [0, 0.5] (a log factor), got {self.aug_zoom!r}")
        if not 0.0 <= self.aug_tilt_deg <= MAX_TILT_DEG:
            raise ValueError(f"AgentConfig.aug_tilt_deg must be in [0, {MAX_TILT_DEG:g}] degrees, "
                             f"got {self.aug_tilt_deg!r}")
        if not 0.0 <= self.aug_colour_jitter <= 1.0:
            raise ValueError(f"AgentConfig.aug_colour_jitter must be in [0, 1], got {self.aug_colour_jitter!r}")
        if (self.aug_rotate_deg or self.aug_zoom or self.aug_tilt_deg or self.aug_colour_jitter) and not self.augment:
            raise ValueError("AgentConfig.aug_rotate_deg, aug_zoom, aug_tilt_deg and aug_colour_jitter apply only with "
                             "augment=True; set augment=True or leave them at 0")

    def check_view_camera(self, camera: str, camera_fovy: float | None) -> None:
        """``aug_tilt_deg`` warps by the homography of the front camera's 45-degree view: refuse it for another
        camera or field of view, whose angles it would get wrong. TrainConfig and DistillConfig call this."""
        if self.aug_tilt_deg and (camera != "front" or camera_fovy not in (None, TILT_FOVY_DEG)):
            view = f"camera {camera!r}" + ("" if camera_fovy is None else f" at camera_fovy {camera_fovy:g}")
            raise ValueError(f"aug_tilt_deg assumes the front camera's {TILT_FOVY_DEG:g}-degree field of view, but "
                             f"this run uses {view}; leave aug_tilt_deg at 0 (aug_rotate_deg, aug_zoom and aug_pad do "
                             "not depend on the camera)")

    def check_image_kind(self, image_kind: str) -> None:
        """A depth image (robo_asym.specs.encode_depth) is measurements, not colours: random convolution and the
        colour jitter would mix or rescale its depth and validity channels, and rotation, zoom and tilt resample it
        bilinearly, inventing depths across edges and holes. Refuse them for a depth camera (the random shift moves
        whole pixels and stays). TrainConfig and DistillConfig call this."""
        used = [name for name in ("random_conv", "aug_colour_jitter", "aug_rotate_deg", "aug_zoom", "aug_tilt_deg")
                if getattr(self, name)]
        if image_kind == "depth" and used:
            raise ValueError(f"{', '.join(used)} would corrupt a depth camera's image (they mix its channels or "
                             "blend depths across edges); leave them at 0 with image_kind depth (aug_pad's random "
                             "shift stays)")

    def _check_rates(self) -> None:
        if not 0.0 < self.gamma < 1.0:
            raise ValueError(f"AgentConfig.gamma must be in (0, 1), got {self.gamma}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"AgentConfig.tau must be in (0, 1], got {self.tau}")
        for name in ("actor_lr", "critic_lr", "adam_eps", "norm_clip", "norm_eps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"AgentConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("target_noise", "target_noise_clip", "action_l2", "aux_weight", "bc_weight", "explore_noise"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"AgentConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.random_eps <= 1.0:
            raise ValueError(f"AgentConfig.random_eps must be in [0, 1], got {self.random_eps}")
        if self.grad_clip_norm is not None and not self.grad_clip_norm > 0:
            raise ValueError(f"AgentConfig.grad_clip_norm must be None or > 0, got {self.grad_clip_norm}")
        if not 0.0 <= self.random_conv <= 1.0:
            raise ValueError(f"AgentConfig.random_conv must be a probability in [0, 1], got {self.random_conv}")

    def _check_encoder_sharing(self) -> None:
        if self.freeze_encoder and not self.uses_pixel_actor:
            raise ValueError(f"AgentConfig.freeze_encoder keeps a pixel actor's CNN fixed, and actor {self.actor!r} "
                             f"has none; valid actors: {list(PIXEL_ACTOR_KINDS)}")
        if self.critic_share_actor_encoder and not self.uses_history_critic:
            raise ValueError(
                "AgentConfig.critic_share_actor_encoder applies to history critics only; "
                f"critic={self.critic!r} has no image encoder (choose critic in {HISTORY_CRITIC_KINDS})"
            )
        if self.critic_share_actor_encoder and not self.uses_pixel_actor:
            raise ValueError(
                "AgentConfig.critic_share_actor_encoder needs a pixel actor "
                f"(actor in {PIXEL_ACTOR_KINDS}); actor {self.actor!r} has no CNN"
            )

    def _check_strong_aug(self) -> None:
        for name in ("svea_alpha", "svea_beta"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"AgentConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.strong_aug_mode != "svea":
            return
        if self.random_conv == 0:
            raise ValueError("AgentConfig.strong_aug_mode='svea' needs a strong augmentation: set "
                             "AgentConfig.random_conv > 0 (the probability of the random convolution), "
                             "or use strong_aug_mode='all'")
        if not self.svea_beta > 0:
            raise ValueError("AgentConfig.strong_aug_mode='svea' needs AgentConfig.svea_beta > 0 (the weight "
                             "of the random-convolution view); with 0 the second view costs compute for nothing")
        if not self.reads_images:
            raise ValueError(f"AgentConfig.strong_aug_mode='svea' needs a network that reads images "
                             f"(actor in {PIXEL_ACTOR_KINDS} or critic in {HISTORY_CRITIC_KINDS} beside a "
                             f"non-percept actor); actor {self.actor!r} and critic {self.critic!r} read none "
                             "(a history critic beside a percept actor reads percept)")

    @property
    def uses_pixel_actor(self) -> bool:
        """True for the deployable image-based actors (:data:`robo_asym.algorithms.kinds.PIXEL_ACTOR_KINDS`)."""
        return self.actor in PIXEL_ACTOR_KINDS

    @property
    def uses_percept_actor(self) -> bool:
        """True for the actors that read ``percept`` (:data:`robo_asym.algorithms.kinds.PERCEPT_ACTOR_KINDS`);
        a history critic beside one reads ``percept`` too, not images."""
        return self.actor in PERCEPT_ACTOR_KINDS

    @property
    def reads_images(self) -> bool:
        """Whether any network of this agent reads camera images (then the env renders)."""
        return self.uses_pixel_actor or (self.uses_history_critic and not self.uses_percept_actor)

    @property
    def uses_history_critic(self) -> bool:
        """True for critics with a history encoder (:data:`robo_asym.algorithms.kinds.HISTORY_CRITIC_KINDS`)."""
        return CRITIC_READS[self.critic].history

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON dict (tuples become lists). Fields added since runs were first saved (OMITTED_AT_DEFAULT) are
        left out at their defaults, so that such a config reads as the same recipe as one saved before them (eval's
        across-seeds groups) and stays readable by versions before them."""
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()
                if not (k in OMITTED_AT_DEFAULT and v == getattr(AgentConfig, k))}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> AgentConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError`` naming the valid ones."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown AgentConfig fields {unknown}; valid fields: {sorted(names)}")
        return cls(**dict(d))
