"""The network kinds, defined once and without torch: actors, critics, recurrent cores, encoder precision.

Configurations (:mod:`robo_asym.algorithms.config`, :mod:`robo_asym.distill.config`) validate against
these, so building or printing a configuration (``robo-asym train --help``) never imports torch;
:mod:`robo_asym.networks` imports them from here and builds one network class per kind.

A kind is defined by the inputs it reads: :data:`ACTOR_READS` and :data:`CRITIC_READS` are the one
table each, and the derived tuples (:data:`PIXEL_ACTOR_KINDS`, :data:`HISTORY_CRITIC_KINDS`) follow from
them. Each actor class declares the same facts (``reads_image``/``reads_state``/``reads_percept``);
``tests/unit/test_kinds.py`` checks that :data:`robo_asym.networks.ACTOR_CLASSES` agrees with :data:`ACTOR_READS`.

The module imports nothing (it lives here, not in :mod:`robo_asym.networks`, whose package imports torch).
"""

from __future__ import annotations

from typing import Literal, NamedTuple, get_args

__all__ = [
    "ACTOR_KINDS",
    "ACTOR_READS",
    "CORE_KINDS",
    "CRITIC_KINDS",
    "CRITIC_READS",
    "ENCODER_HEADS",
    "ENCODER_PRECISIONS",
    "HISTORY_CRITIC_KINDS",
    "MAX_TILT_DEG",
    "TILT_FOVY_DEG",
    "PERCEPT_ACTOR_KINDS",
    "PIXEL_ACTOR_KINDS",
    "ActorKind",
    "ActorReads",
    "CoreKind",
    "CriticKind",
    "CriticReads",
    "EncoderHead",
    "EncoderPrecision",
]

#: The largest tilt of the view augmentation (degrees): beyond it the corners of a square 45-degree view
#: at zoom 1 would look past 90 degrees off-axis.  Here so that configurations can check it without torch.
MAX_TILT_DEG = 30.0
#: Vertical field of view (degrees) of the pinhole whose rotation the tilt augmentation simulates: the
#: front camera's.  The tilt's angles are exact for a camera with this field of view.
TILT_FOVY_DEG = 45.0

#: Actor kinds (one class each in :data:`robo_asym.networks.ACTOR_CLASSES`).
ActorKind = Literal["recurrent", "frame-stack", "state", "recurrent-percept"]
ACTOR_KINDS: tuple[ActorKind, ...] = get_args(ActorKind)


class ActorReads(NamedTuple):
    """The observations an actor kind reads besides the desired goal (and its own previous action)."""

    image: bool  # camera images (then the actor has a CNN encoder)
    state: bool  # the privileged simulator state (never deployable then)
    percept: bool = False  # obs["percept"]: what a perfect perception module reads off the image (no CNN)


#: What each actor kind reads; the one table to extend with a new kind.
ACTOR_READS: dict[ActorKind, ActorReads] = {
    "recurrent": ActorReads(image=True, state=False),
    "frame-stack": ActorReads(image=True, state=False),
    "state": ActorReads(image=False, state=True),
    "recurrent-percept": ActorReads(image=False, state=False, percept=True),
}
#: The deployable kinds: they read images and never the privileged state.
PIXEL_ACTOR_KINDS: tuple[ActorKind, ...] = tuple(
    k for k in ACTOR_KINDS if ACTOR_READS[k].image and not ACTOR_READS[k].state
)
#: The kinds that read ``percept`` (``obs_mode="percept"``): history policies without the privileged state and
#: without a CNN, for studying partial observability apart from perception (not exported for a robot: a
#: real robot has no perfect perception module).
PERCEPT_ACTOR_KINDS: tuple[ActorKind, ...] = tuple(k for k in ACTOR_KINDS if ACTOR_READS[k].percept)

#: Critic kinds (see :mod:`robo_asym.networks.critics`).
CriticKind = Literal["state", "history-state", "history"]
CRITIC_KINDS: tuple[CriticKind, ...] = get_args(CriticKind)


class CriticReads(NamedTuple):
    """The inputs a critic kind's heads read besides the goal and the action."""

    history: bool  # c_t from a HistoryEncoder (images, proprio, previous actions)
    state: bool  # the privileged simulator state s_t


#: What each critic kind reads; the one table to extend with a new kind.
CRITIC_READS: dict[CriticKind, CriticReads] = {
    "state": CriticReads(history=False, state=True),
    "history-state": CriticReads(history=True, state=True),
    "history": CriticReads(history=True, state=False),
}
#: The critic kinds that own a history encoder (which reads images, or ``percept`` beside a percept actor).
HISTORY_CRITIC_KINDS: tuple[CriticKind, ...] = tuple(k for k in CRITIC_KINDS if CRITIC_READS[k].history)

#: Recurrent cell kinds (see :mod:`robo_asym.networks.recurrent`).
CoreKind = Literal["gru", "lstm"]
CORE_KINDS: tuple[CoreKind, ...] = get_args(CoreKind)

#: Compute precision of the conv stack: float32, or bfloat16 under autocast (weights stay float32).
EncoderPrecision = Literal["float32", "bfloat16"]
ENCODER_PRECISIONS: tuple[EncoderPrecision, ...] = get_args(EncoderPrecision)

#: How the CNN's last feature map becomes a vector: "flatten" (DrQ-v2: every activation into the trunk)
#: or "spatial-softmax" (Levine et al. 2016: each channel's soft-argmax image position, 2 numbers per
#: channel, into the trunk).
EncoderHead = Literal["flatten", "spatial-softmax"]
ENCODER_HEADS: tuple[EncoderHead, ...] = get_args(EncoderHead)
