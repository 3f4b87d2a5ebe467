"""Deterministic goal-conditioned actors ``mu(., g) -> a in [-1, 1]^A``.

Three kinds share one calling convention: every ``forward`` takes a *sequence* with leading
shape ``(B, T)``, an explicit ``hidden`` (a tuple of tensors) carried from the step before,
and ``first`` bool ``(B, T)`` marking episode starts; it returns :class:`ActorOutput`.  A
single environment step is ``T = 1``.  Vector inputs (proprio, goal, state) arrive already
normalised (see :mod:`robo_asym.networks.normalizer`); the previous action is zeroed where
``first`` is True inside the network, so rollouts, training sequences and exports agree.

Pixel actors take exactly ``(image, proprio, desired_goal, prev_action, hidden, first)``:
there is no argument through which ``state`` or ``achieved_goal`` could reach them.

``RecurrentPixelActor`` (memory-based policy, Ni et al. 2022; R2D2-style core)::

    z_t  = CNN(image_t)                                       (B, T, F)
    x_t  = [z_t, proprio_t, g_t, first_t ? 0 : a_{t-1}]      (B, T, F + P + G + A)
    c_t  = RNN(x_t, first_t ? 0 : c_{t-1})                    (B, T, H)
    a_t  = tanh(MLP(c_t))                                     (B, T, A)

``FrameStackPixelActor`` (feed-forward over the last ``k`` frames, late fusion)::

    a_t = tanh(MLP([z_{t-k+1}, ..., z_t, p_{t-k+1}, ..., p_t, g_t, a_{t-1}]))

Frames before the episode start repeat the first frame, like gymnasium's
``FrameStackObservation`` with ``padding_type="reset"``.  Each frame is encoded once and
the features are stacked (late fusion) rather than stacking raw frames as channels, so a
training sequence of ``T`` frames costs ``T + k - 1`` encoder images instead of ``k * T``.
``hidden = (frames uint8 (B, k, H, W, 3), proprio (B, k, P))``, newest last.

``RecurrentPerceptActor`` (the recurrent actor without its CNN, for partial observability apart from
perception): ``x_t = [percept_t, proprio_t, g_t, first_t ? 0 : a_{t-1}]``, then the same core and head.
``percept`` is what a perfect perception module would read off the image (``obs_mode="percept"``,
:data:`robo_asym.specs.PERCEPT_LAYOUT`): never the privileged state.

``StateActor`` (the state-based HER upper bound, Andrychowicz et al. 2017):
``a_t = tanh(MLP([s_t, g_t]))``; privileged, never exported for a real robot.

Every kind implements :class:`SequenceActor`, the one protocol an agent drives them through:
it reads its own inputs from an observation dict (:meth:`SequenceActor.select_obs`) and from a
prepared :class:`SequenceInputs` (:meth:`SequenceActor.read_inputs`), so no caller branches on
the kind.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, NamedTuple, Protocol

import torch
from torch import Tensor, nn

from robo_asym.algorithms.kinds import ACTOR_KINDS as ACTOR_KINDS
from robo_asym.algorithms.kinds import PIXEL_ACTOR_KINDS as PIXEL_ACTOR_KINDS
from robo_asym.algorithms.kinds import ActorKind, CoreKind, EncoderHead
from robo_asym.networks.encoders import ConvEncoder, mlp
from robo_asym.networks.keypoints import KeypointReadout
from robo_asym.networks.normalizer import RunningNormalizer
from robo_asym.networks.recurrent import RecurrentCore
from robo_asym.specs import DESIRED_GOAL, IMAGE, PERCEPT, PROPRIO, PROPRIO_LAYOUT, STATE, actor_view

ActorHidden = tuple[Tensor, ...]
_GRIP = slice(*PROPRIO_LAYOUT["grip_pos"])


class SequenceInputs(NamedTuple):
    """Normalised network inputs over ``(B, T)`` frames, prepared once per batch (or step, ``T = 1``).

    Each network reads only its own fields (:meth:`SequenceActor.read_inputs`); a field that no
    network of the agent reads is None.
    """

    image: Tensor | None  # uint8 (B, T, H, W, 3)
    proprio: Tensor | None  # (B, T, P) normalised
    goal: Tensor  # (B, T, G) normalised desired goal
    state: Tensor | None  # (B, T, D) normalised privileged state
    prev_action: Tensor  # (B, T, A): a_{t-1}
    first: Tensor  # (B, T) bool: episode starts
    percept: Tensor | None = None  # (B, T, Dp) normalised percept (obs_mode="percept")

    def window(self, start: int, stop: int) -> SequenceInputs:
        """Frames ``[start, stop)`` of every field (views)."""
        return SequenceInputs(*(None if x is None else x[:, start:stop] for x in self))


class ActorObsLike(Protocol):
    """One step of actor inputs as tensors (e.g. ``robo_asym.specs.ActorObs`` of tensors).

    ``image`` uint8 ``(B, H, W, 3)``, ``proprio`` ``(B, P)`` and ``desired_goal`` ``(B, G)``,
    the latter two already normalised.
    """

    image: Tensor | None
    proprio: Tensor
    desired_goal: Tensor


class ActorOutput(NamedTuple):
    """Result of an actor's sequence forward."""

    action: Tensor  # (B, T, A) in [-1, 1]
    hidden: ActorHidden  # state after the last step
    features: Tensor | None  # (B, T, F) image features of each step's current frame (pixel actors)


def _check_seq(name: str, x: Tensor, lead: tuple[int, ...], last: int | None) -> None:
    if torch.jit.is_tracing():  # shapes are symbolic while tracing an export
        return
    if tuple(x.shape[:2]) != lead or (last is not None and x.shape[-1] != last):
        want = f"{lead + ((last,) if last is not None else ())}"
        raise ValueError(f"{name}: expected shape {want} (B, T, ...), got {tuple(x.shape)}")


def _mask_prev_action(prev_action: Tensor, first: Tensor) -> Tensor:
    """Zero ``a_{t-1}`` at episode starts: ``(B, T, A)``."""
    return prev_action * (~first).to(prev_action.dtype).unsqueeze(-1)


class _RecurrentMemory:
    """The recurrent actors' shared memory and head: [sense, proprio, goal, masked previous action] ->
    GRU/LSTM -> MLP -> tanh. A mixin of an ``nn.Module`` actor that sets proprio_dim, goal_dim and action_dim."""

    proprio_dim: int
    goal_dim: int
    action_dim: int

    def _build_memory(self, sense_dim: int, core: CoreKind, rnn_hidden_dim: int, mlp_hidden: Sequence[int]) -> None:
        width = sense_dim + self.proprio_dim + self.goal_dim + self.action_dim
        self.core = RecurrentCore(core, width, rnn_hidden_dim)
        self.head = mlp(rnn_hidden_dim, mlp_hidden, self.action_dim)

    def initial_hidden(self, batch_size: int, device: torch.device | None = None) -> ActorHidden:
        """Zero recurrent state: ``(h,)`` (GRU) or ``(h, c)`` (LSTM), each ``(B, H)``."""
        return self.core.initial_state(batch_size, device)

    def _check_common(self, first: Tensor, proprio: Tensor, desired_goal: Tensor, prev_action: Tensor) -> None:
        lead = tuple(first.shape)
        _check_seq("proprio", proprio, lead, self.proprio_dim)
        _check_seq("desired_goal", desired_goal, lead, self.goal_dim)
        _check_seq("prev_action", prev_action, lead, self.action_dim)

    def _act(self, sense: Tensor, proprio: Tensor, desired_goal: Tensor, prev_action: Tensor, hidden: ActorHidden,
             first: Tensor, features: Tensor | None) -> ActorOutput:
        x = torch.cat([sense, proprio, desired_goal, _mask_prev_action(prev_action, first)], dim=-1)
        c, new_hidden = self.core(x, hidden, first)
        return ActorOutput(torch.tanh(self.head(c)), new_hidden, features)


class SequenceActor(nn.Module):
    """The protocol of every actor kind: how it reads its inputs, and what it costs.

    ``forward(*read_inputs(seq), hidden, seq.first) -> ActorOutput`` over ``(B, T)`` frames.
    """

    #: Whether the actor reads images (then it has a CNN ``encoder``).
    reads_image: ClassVar[bool] = False
    #: Whether the actor reads the privileged state (never deployable then).
    reads_state: ClassVar[bool] = False
    #: Whether the actor reads ``percept`` (a perfect perception module's output; not exported).
    reads_percept: ClassVar[bool] = False

    @staticmethod
    def select_obs(obs: Mapping[str, Any]) -> dict[str, Any]:
        """The entries of an observation dict this kind reads (and nothing else)."""
        raise NotImplementedError

    def read_inputs(self, seq: SequenceInputs) -> tuple[Tensor, ...]:
        """``forward``'s inputs before ``hidden``, taken from a prepared sequence."""
        raise NotImplementedError

    def run(self, seq: SequenceInputs, hidden: ActorHidden) -> ActorOutput:
        """``forward`` over ``seq``, reading only this kind's fields."""
        return self(*self.read_inputs(seq), hidden, seq.first)

    def initial_hidden(self, batch_size: int, device: torch.device | None = None) -> ActorHidden:
        """Memory before an episode's first step (implemented by subclasses)."""
        raise NotImplementedError

    @property
    def buffered_frames(self) -> int:
        """Images re-encoded without gradient by every ``forward`` call besides its ``T`` frames."""
        return 0


class ViewActor(SequenceActor):
    """Base of the actors on the actor view (:func:`robo_asym.specs.actor_view`): one sense (``image`` or
    ``percept``, the :attr:`sense` key, which is also the field's name in ActorObs and SequenceInputs),
    ``proprio``, ``desired_goal`` and the previous action; never the state."""

    #: The sense this kind reads besides proprio and the goal.
    sense: ClassVar[str]
    #: Shape of one step of it, and where it comes from, for error messages.
    sense_hint: ClassVar[str]

    @classmethod
    def select_obs(cls, obs: Mapping[str, Any]) -> dict[str, Any]:
        """:func:`robo_asym.specs.actor_view` of ``obs``: the sense, ``proprio`` and ``desired_goal``."""
        view = actor_view(obs)
        sensed = getattr(view, cls.sense)
        if sensed is None:
            raise ValueError(f"a {cls.sense} actor needs obs[{cls.sense!r}] {cls.sense_hint}")
        return {cls.sense: sensed, PROPRIO: view.proprio, DESIRED_GOAL: view.desired_goal}

    def read_inputs(self, seq: SequenceInputs) -> tuple[Tensor, ...]:
        """``(sense, proprio, desired_goal, prev_action)`` of ``seq``."""
        sensed = getattr(seq, self.sense)
        if sensed is None or seq.proprio is None:
            raise ValueError(f"a {self.sense} actor needs {self.sense} (B, T, ...) and proprio (B, T, P) inputs")
        return sensed, seq.proprio, seq.goal, seq.prev_action


class PixelActor(ViewActor):
    """Base of the deployable pixel actors: a single-step :meth:`act` over ``forward``.

    Reads ``(image, proprio, desired_goal, prev_action)``: the actor view, never the state.
    """

    reads_image: ClassVar[bool] = True
    sense: ClassVar[str] = IMAGE
    sense_hint: ClassVar[str] = "(B, H, W, 3)"

    def act(
        self, obs: ActorObsLike, prev_action: Tensor, hidden: ActorHidden, first: Tensor
    ) -> tuple[Tensor, ActorHidden]:
        """One step for ``B`` episodes: ``obs`` fields ``(B, ...)``, ``prev_action`` ``(B, A)``,
        ``first`` bool ``(B,)`` -> (action ``(B, A)``, new hidden).  Same as ``forward``
        with ``T = 1``; the memory (and ``prev_action``) is reset where ``first`` is True."""
        if obs.image is None:
            raise ValueError("a pixel actor needs obs.image (B, H, W, 3)")
        out = self(
            obs.image.unsqueeze(1), obs.proprio.unsqueeze(1), obs.desired_goal.unsqueeze(1),
            prev_action.unsqueeze(1), hidden, first.unsqueeze(1),
        )
        return out.action.squeeze(1), out.hidden

    def forward(
        self,
        image: Tensor,
        proprio: Tensor,
        desired_goal: Tensor,
        prev_action: Tensor,
        hidden: ActorHidden,
        first: Tensor,
    ) -> ActorOutput:
        """Sequence forward over ``(B, T)`` (implemented by subclasses)."""
        raise NotImplementedError


class RecurrentPixelActor(_RecurrentMemory, PixelActor):
    """CNN + proprio + goal + previous action -> GRU/LSTM -> MLP -> tanh."""

    def __init__(
        self,
        image_shape: tuple[int, int, int],
        proprio_dim: int,
        goal_dim: int,
        action_dim: int,
        core: CoreKind = "gru",
        rnn_hidden_dim: int = 128,
        mlp_hidden: Sequence[int] = (256, 256),
        encoder_channels: int = 32,
        encoder_strides: Sequence[int] = (2, 2, 1, 1),
        feature_dim: int = 64,
        encoder_head: EncoderHead = "flatten",
    ) -> None:
        super().__init__()
        self.proprio_dim, self.goal_dim, self.action_dim = proprio_dim, goal_dim, action_dim
        self.encoder = ConvEncoder(image_shape, encoder_channels, encoder_strides, feature_dim, encoder_head)
        self._build_memory(feature_dim, core, rnn_hidden_dim, mlp_hidden)

    def forward(
        self,
        image: Tensor,
        proprio: Tensor,
        desired_goal: Tensor,
        prev_action: Tensor,
        hidden: ActorHidden,
        first: Tensor,
    ) -> ActorOutput:
        """``image`` uint8 ``(B, T, H, W, 3)``, ``proprio`` ``(B, T, P)``, ``desired_goal``
        ``(B, T, G)``, ``prev_action`` ``(B, T, A)``, ``first`` bool ``(B, T)``."""
        self._check_common(first, proprio, desired_goal, prev_action)
        _check_seq("image", image, tuple(first.shape), None)
        z = self.encoder(image)  # (B, T, F)
        return self._act(z, proprio, desired_goal, prev_action, hidden, first, z)


class FrameStackPixelActor(PixelActor):
    """Feed-forward actor on the last ``k`` frames (late fusion of per-frame CNN features)."""

    def __init__(
        self,
        image_shape: tuple[int, int, int],
        proprio_dim: int,
        goal_dim: int,
        action_dim: int,
        frame_stack: int = 3,
        mlp_hidden: Sequence[int] = (256, 256),
        encoder_channels: int = 32,
        encoder_strides: Sequence[int] = (2, 2, 1, 1),
        feature_dim: int = 64,
        encoder_head: EncoderHead = "flatten",
    ) -> None:
        super().__init__()
        if frame_stack < 1:
            raise ValueError(f"frame_stack must be >= 1, got {frame_stack}")
        self.k = int(frame_stack)
        self.image_shape = tuple(int(v) for v in image_shape)
        self.proprio_dim, self.goal_dim, self.action_dim = proprio_dim, goal_dim, action_dim
        self.encoder = ConvEncoder(image_shape, encoder_channels, encoder_strides, feature_dim, encoder_head)
        in_dim = self.k * (feature_dim + proprio_dim) + goal_dim + action_dim
        self.head = mlp(in_dim, mlp_hidden, action_dim)

    @property
    def buffered_frames(self) -> int:
        """The ``k - 1`` buffered frames re-encoded (without gradient) by every call."""
        return self.k - 1

    def initial_hidden(self, batch_size: int, device: torch.device | None = None) -> ActorHidden:
        """Empty frame buffer ``(zeros uint8 (B, k, H, W, 3), zeros (B, k, P))``.

        Its contents are never used: the first step of an episode has ``first=True`` and
        fills the buffer with copies of that frame.
        """
        dev = device if device is not None else self.head[0].weight.device
        return (
            torch.zeros(batch_size, self.k, *self.image_shape, dtype=torch.uint8, device=dev),
            torch.zeros(batch_size, self.k, self.proprio_dim, device=dev),
        )

    def forward(
        self,
        image: Tensor,
        proprio: Tensor,
        desired_goal: Tensor,
        prev_action: Tensor,
        hidden: ActorHidden,
        first: Tensor,
    ) -> ActorOutput:
        """Same shapes as :meth:`RecurrentPixelActor.forward`; ``hidden`` is the frame buffer.

        The ``k - 1`` buffered frames are re-encoded without gradient (the buffer plays the
        role of a detached recurrent state); the ``T`` new frames are encoded once each.
        """
        lead = tuple(first.shape)
        _check_seq("proprio", proprio, lead, self.proprio_dim)
        _check_seq("desired_goal", desired_goal, lead, self.goal_dim)
        _check_seq("prev_action", prev_action, lead, self.action_dim)
        _check_seq("image", image, lead, None)
        buf_frames, buf_proprio = hidden
        b, t = lead
        k = self.k
        z_new = self.encoder(image)  # (B, T, F)
        if k > 1:
            with torch.no_grad():
                z_buf = self.encoder(buf_frames[:, 1:])  # (B, k-1, F)
            z_ext = torch.cat([z_buf, z_new], dim=1)  # (B, L, F), L = k - 1 + T
            frames_ext = torch.cat([buf_frames[:, 1:], image], dim=1)
            proprio_ext = torch.cat([buf_proprio[:, 1:], proprio], dim=1)
            first_ext = torch.cat([torch.zeros_like(first[:, :1]).expand(b, k - 1), first], dim=1)
        else:
            z_ext, frames_ext, proprio_ext, first_ext = z_new, image, proprio, first
        length = first_ext.shape[1]
        pos = torch.arange(length, device=first.device).unsqueeze(0).expand(b, length)
        # Index of the most recent episode start at or before each position (0 if none): a running maximum, taken
        # as the maximum over the positions j <= i (L is k - 1 + T, small), which ONNX exports (cummax it does not).
        starts = torch.where(first_ext, pos, torch.zeros_like(pos))  # (B, L)
        earlier = pos[:1].transpose(0, 1) >= pos[:1]  # (L, L): [i, j] is j <= i
        start = torch.where(earlier, starts.unsqueeze(1), torch.zeros_like(starts).unsqueeze(1)).amax(dim=-1)
        out_pos = torch.arange(t, device=first.device) + (k - 1)  # (T,)
        lags = torch.arange(k - 1, -1, -1, device=first.device)  # oldest .. newest
        idx = out_pos[:, None] - lags[None, :]  # (T, k)
        idx = torch.maximum(idx.unsqueeze(0), start[:, out_pos].unsqueeze(-1))  # (B, T, k)
        bi = torch.arange(b, device=first.device)[:, None, None]
        z_stack = z_ext[bi, idx]  # (B, T, k, F)
        p_stack = proprio_ext[bi, idx]  # (B, T, k, P)
        x = torch.cat(
            [
                z_stack.flatten(2),
                p_stack.flatten(2),
                desired_goal,
                _mask_prev_action(prev_action, first),
            ],
            dim=-1,
        )
        action = torch.tanh(self.head(x))
        last = idx[:, -1]  # (B, k)
        bl = torch.arange(b, device=first.device)[:, None]
        new_hidden = (frames_ext[bl, last], proprio_ext[bl, last])
        return ActorOutput(action, new_hidden, z_new)


class RecurrentPerceptActor(_RecurrentMemory, ViewActor):
    """percept + proprio + goal + previous action -> GRU/LSTM -> MLP -> tanh (no CNN, no state)."""

    reads_percept: ClassVar[bool] = True
    sense: ClassVar[str] = PERCEPT
    sense_hint: ClassVar[str] = "(B, Dp): make the env with obs_mode='percept'"

    def __init__(
        self,
        percept_dim: int,
        proprio_dim: int,
        goal_dim: int,
        action_dim: int,
        core: CoreKind = "gru",
        rnn_hidden_dim: int = 128,
        mlp_hidden: Sequence[int] = (256, 256),
    ) -> None:
        super().__init__()
        if percept_dim < 1:
            raise ValueError(f"a percept actor needs percept_dim >= 1 (obs_mode='percept'), got {percept_dim}")
        self.percept_dim, self.proprio_dim = percept_dim, proprio_dim
        self.goal_dim, self.action_dim = goal_dim, action_dim
        self._build_memory(percept_dim, core, rnn_hidden_dim, mlp_hidden)

    def forward(
        self,
        percept: Tensor,
        proprio: Tensor,
        desired_goal: Tensor,
        prev_action: Tensor,
        hidden: ActorHidden,
        first: Tensor,
    ) -> ActorOutput:
        """``percept`` ``(B, T, Dp)``, ``proprio`` ``(B, T, P)``, ``desired_goal`` ``(B, T, G)`` (normalised),
        ``prev_action`` ``(B, T, A)``, ``first`` bool ``(B, T)``."""
        _check_seq("percept", percept, tuple(first.shape), self.percept_dim)
        self._check_common(first, proprio, desired_goal, prev_action)
        return self._act(percept, proprio, desired_goal, prev_action, hidden, first, None)


class ModularPixelActor(_RecurrentMemory, PixelActor):
    """A perception module and a percept controller in one deployable pixel actor::

        z_t   = CNN(image_t)
        b_t   = R([z_t, gripper_t]) * sigma_b + mu_b          (the block's world position, estimated)
                [+ gripper_t, for a module that regresses the block relative to the gripper]
        a_t   = the recurrent percept actor on [norm_p(b_t), proprio_t, g_t, a_{t-1}]

    The encoder and the read-out ``R`` come from a perception probe (eval/perception_probe.py --save-encoder,
    read-out "linear", "mlp" or "mlp+gripper"; the gripper's world position is recovered from the normalised
    proprio), the memory and head from a trained ``recurrent-percept`` run, whose percept normaliser
    ``norm_p`` comes with them. A module trained with ``--target block-gripper`` (``estimate_relative``)
    reads the block's offset from the gripper, and the gripper's known position is added back. It reads only
    the actor view (image, proprio, goal, previous action): the estimate replaces the perfect percept, so what
    the controller was trained to tolerate (percept errors) is what it meets. Built by
    :func:`robo_asym.deploy.export.compose_policy`.

    A :class:`~robo_asym.networks.keypoints.KeypointReadout` module reads the conv stack's maps instead of the
    features: it finds the block and the gripper in the image and places the block through the nominal camera,
    corrected by the gripper's known position (no statistics: ``estimate_stats`` and ``gripper_stats`` unused).
    """

    def __init__(
        self,
        encoder: ConvEncoder,
        readout: nn.Module,
        readout_uses_gripper: bool,
        estimate_stats: tuple[Tensor, Tensor],
        gripper_stats: tuple[Tensor, Tensor] | None,
        proprio_norm: RunningNormalizer,
        percept_norm: RunningNormalizer,
        goal_dim: int,
        action_dim: int,
        core: CoreKind = "gru",
        rnn_hidden_dim: int = 128,
        mlp_hidden: Sequence[int] = (256, 256),
        estimate_relative: bool = False,
    ) -> None:
        super().__init__()
        if readout_uses_gripper and gripper_stats is None:
            raise ValueError("a read-out that uses the gripper needs the gripper's statistics")
        self.proprio_dim, self.goal_dim, self.action_dim = proprio_norm.dim, goal_dim, action_dim
        self.encoder, self.readout, self.readout_uses_gripper = encoder, readout, bool(readout_uses_gripper)
        self.register_buffer("est_mean", estimate_stats[0].float().clone())
        self.register_buffer("est_std", estimate_stats[1].float().clone())
        grip = gripper_stats or (torch.zeros(3), torch.ones(3))
        self.register_buffer("grip_mean", grip[0].float().clone())
        self.register_buffer("grip_std", grip[1].float().clone())
        self.estimate_relative = bool(estimate_relative)
        # saved with the weights, so that a composed file's module is read back as it reads (perception_from_policy)
        self.register_buffer("est_relative", torch.tensor(float(self.estimate_relative)))
        # the proprio's normalisation, to read the gripper's world position back (the first 3 values)
        self.register_buffer("proprio_mean", proprio_norm.mean_f32.clone())
        self.register_buffer("proprio_std", proprio_norm.std_f32.clone())
        self.percept_norm = percept_norm
        self._build_memory(percept_norm.dim, core, rnn_hidden_dim, mlp_hidden)

    def gripper(self, proprio: Tensor) -> Tensor:
        """The gripper's world position ``(..., 3)`` read back from normalised ``proprio``: exact within the
        normaliser's clip (+-5 sigma of the controller's gripper positions, tens of cm)."""
        return proprio[..., _GRIP] * self.proprio_std[_GRIP] + self.proprio_mean[_GRIP]

    def estimate(self, z: Tensor, proprio: Tensor) -> Tensor:
        """The block's estimated world position ``(B, T, 3)`` from features ``z`` and normalised ``proprio``."""
        if not (self.readout_uses_gripper or self.estimate_relative):
            return self.readout(z) * self.est_std + self.est_mean
        # a relative module's estimate takes any clipping error of the gripper's position one for one
        gripper = self.gripper(proprio)
        x = torch.cat([z, (gripper - self.grip_mean) / self.grip_std], dim=-1) if self.readout_uses_gripper else z
        out = self.readout(x) * self.est_std + self.est_mean
        return out + gripper if self.estimate_relative else out

    def forward(
        self,
        image: Tensor,
        proprio: Tensor,
        desired_goal: Tensor,
        prev_action: Tensor,
        hidden: ActorHidden,
        first: Tensor,
    ) -> ActorOutput:
        """Same inputs as :meth:`RecurrentPixelActor.forward`."""
        self._check_common(first, proprio, desired_goal, prev_action)
        _check_seq("image", image, tuple(first.shape), None)
        if isinstance(self.readout, KeypointReadout):
            lead = image.shape[:-3]
            maps = self.encoder.feature_maps(image.reshape(-1, *image.shape[-3:]))
            block = self.readout(maps, self.gripper(proprio).reshape(-1, 3)).reshape(*lead, 3)
            return self._act(self.percept_norm(block), proprio, desired_goal, prev_action, hidden, first, None)
        z = self.encoder(image)
        sense = self.percept_norm(self.estimate(z, proprio))
        return self._act(sense, proprio, desired_goal, prev_action, hidden, first, z)


class StateActor(SequenceActor):
    """Oracle actor ``tanh(MLP([s_t, g_t]))`` on the privileged state (no memory)."""

    reads_state: ClassVar[bool] = True

    @staticmethod
    def select_obs(obs: Mapping[str, Any]) -> dict[str, Any]:
        """``state`` and ``desired_goal`` of ``obs``."""
        return {STATE: obs[STATE], DESIRED_GOAL: obs[DESIRED_GOAL]}

    def read_inputs(self, seq: SequenceInputs) -> tuple[Tensor, ...]:
        """``(state, desired_goal)`` of ``seq``."""
        if seq.state is None:
            raise ValueError("the state actor needs state (B, T, D) inputs")
        return seq.state, seq.goal

    def __init__(
        self, state_dim: int, goal_dim: int, action_dim: int, mlp_hidden: Sequence[int] = (256, 256)
    ) -> None:
        super().__init__()
        self.state_dim, self.goal_dim, self.action_dim = state_dim, goal_dim, action_dim
        self.head = mlp(state_dim + goal_dim, mlp_hidden, action_dim)

    def initial_hidden(self, batch_size: int, device: torch.device | None = None) -> ActorHidden:
        """No memory: the empty tuple."""
        return ()

    def act(
        self, state: Tensor, desired_goal: Tensor, hidden: ActorHidden, first: Tensor
    ) -> tuple[Tensor, ActorHidden]:
        """One step: ``state`` ``(B, D)``, ``desired_goal`` ``(B, G)`` -> (action ``(B, A)``, ())."""
        out = self(state.unsqueeze(1), desired_goal.unsqueeze(1), hidden, first.unsqueeze(1))
        return out.action.squeeze(1), out.hidden

    def forward(self, state: Tensor, desired_goal: Tensor, hidden: ActorHidden, first: Tensor) -> ActorOutput:
        """``state`` ``(B, T, D)``, ``desired_goal`` ``(B, T, G)`` -> action ``(B, T, A)``."""
        lead = tuple(first.shape)
        _check_seq("state", state, lead, self.state_dim)
        _check_seq("desired_goal", desired_goal, lead, self.goal_dim)
        return ActorOutput(torch.tanh(self.head(torch.cat([state, desired_goal], dim=-1))), (), None)


#: The class of each actor kind.
ACTOR_CLASSES: dict[ActorKind, type[SequenceActor]] = {
    "recurrent": RecurrentPixelActor,
    "frame-stack": FrameStackPixelActor,
    "state": StateActor,
    "recurrent-percept": RecurrentPerceptActor,
}


class ExportedPixelActor(nn.Module):
    """Deployable single-step policy: normalisers + pixel actor, no privileged inputs.

    ``forward(image uint8 (B, H, W, 3), proprio (B, P), desired_goal (B, G),
    prev_action (B, A), hidden tuple, first bool (B,)) -> (action (B, A), hidden)``.
    Raw (un-normalised) proprio and goal go in; the running statistics are buffers inside.
    Traceable with ``torch.jit.trace``.
    """

    def __init__(
        self, actor: PixelActor, proprio_norm: RunningNormalizer, goal_norm: RunningNormalizer
    ) -> None:
        super().__init__()
        self.actor = actor
        self.proprio_norm = proprio_norm
        self.goal_norm = goal_norm

    def forward(
        self,
        image: Tensor,
        proprio: Tensor,
        desired_goal: Tensor,
        prev_action: Tensor,
        hidden: ActorHidden,
        first: Tensor,
    ) -> tuple[Tensor, ActorHidden]:
        out = self.actor(
            image.unsqueeze(1),
            self.proprio_norm(proprio).unsqueeze(1),
            self.goal_norm(desired_goal).unsqueeze(1),
            prev_action.float().unsqueeze(1),
            hidden,
            first.bool().unsqueeze(1),
        )
        return out.action.squeeze(1), out.hidden
