"""Aggregated DAgger data and the student's supervised loss.

Storage: an :class:`~robo_asym.replay.EpisodeReplay` holds each labelled episode exactly as it was
executed (observations and the **executed** actions, whoever chose them), and a parallel array holds
the teacher's label for every step, indexed by the replay slot. Executed actions are what the
recurrent student's ``prev_action`` input sees, because at deployment the actor is fed the action
that was actually applied; the labels are only ever regression targets. Sampling is the replay's own
(windows of ``burn_in + seq_len`` steps, episodes drawn in proportion to their length); the labels of
a window are cut at the same steps.

Loss (Ross et al. 2011's supervised step, as the behaviour-cloning loss of
:func:`robo_asym.algorithms.learner.bc_loss`), over the trained steps ``m_t`` (the last ``seq_len``
real steps of each window; the burn-in runs without gradient)::

    L = sum_t m_t ||mu(h_t) - a*_t||^2 / (A sum_t m_t),     a*_t the teacher's label at step t
      + aux_weight * sum_t m_t ||W z_t + b - norm(p_t)||^2 / (3 sum_t m_t),    p_t the block's position

The second term is the RL actor's auxiliary loss (``agent.aux_weight``; 0 turns it off): a linear
head on the student's image features ``z_t`` regresses the block's (for reach, the gripper's)
normalised position (:func:`robo_asym.specs.block_position`; on peek_push not ``achieved_goal``, which
holds the hidden pad's offset). It is a regression target only, never an input. Without it
the student must find the block from action labels alone; on push that did not leave the floor in
2,700 updates (eval/RESULTS.md).

``h_t`` is the student's history built only from :func:`robo_asym.specs.actor_view` keys (image, proprio,
desired goal) and the executed previous actions; no privileged key (``state``, ``achieved_goal``) reaches it.
Images get the learner's weak augmentation when ``agent.augment``
(:func:`~robo_asym.algorithms.learner.weak_augment`: rotation, zoom and tilt if configured, then the DrQ
random shift of Kostrikov et al. 2020, then the colour jitter if configured), then the random convolution (Lee
et al. 2020) with probability ``agent.random_conv`` per sequence: ``strong_aug_mode="all"`` trains on the
convolved batch, ``"svea"`` on both views with weights ``svea_alpha`` / ``svea_beta`` (Hansen, Su & Wang
2021).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from robo_asym.algorithms.learner import aux_error_cm, aux_loss, bc_loss, weak_augment
from robo_asym.algorithms.policy import ActorPolicy
from robo_asym.io import atomic_write
from robo_asym.networks import apply_random_conv, draw_random_conv, random_conv
from robo_asym.replay import EpisodeReplay, SequenceSample
from robo_asym.specs import ACHIEVED_GOAL, ACTOR_KEYS, IMAGE, STATE, ObsSpec, block_position


class LabelledReplay:
    """Every labelled episode of the run (never overwritten): executed episodes plus teacher labels."""

    def __init__(self, obs_spec: ObsSpec, max_episodes: int, max_episode_steps: int) -> None:
        self.replay = EpisodeReplay(obs_spec, max_episodes * max_episode_steps, max_episode_steps)
        self.labels = np.zeros((self.replay.n_slots, max_episode_steps, obs_spec.action_dim), dtype=np.float32)

    @property
    def num_episodes(self) -> int:
        return self.replay.num_episodes

    def add(self, episode: Mapping[str, Any], labels: np.ndarray) -> int:
        """Store ``episode`` (``obs`` (T+1, ...) and the executed ``action`` (T, A)) with its teacher
        ``labels`` (T, A); refuses to overwrite (DAgger aggregates all data)."""
        if self.replay.num_episodes == self.replay.n_slots:
            raise ValueError(f"the aggregate holds {self.replay.n_slots} episodes and is full")
        labels = np.asarray(labels, dtype=np.float32)
        if labels.shape != np.shape(episode["action"]):
            raise ValueError(f"labels {labels.shape} must match the episode's actions {np.shape(episode['action'])}")
        slot = self.replay.add_episode(episode)
        t = labels.shape[0]
        self.labels[slot, :t] = labels
        self.labels[slot, t:] = 0.0
        return slot

    def episode(self, slot: int) -> dict[str, Any]:
        """Read-only views of stored episode ``slot``: ``obs``, executed ``action`` and teacher ``labels``."""
        state = self.replay.state_dict()
        t = int(state["length"][slot])
        obs = {k[len("obs."):]: v[slot, : t + 1] for k, v in state.items() if k.startswith("obs.")}
        return {"obs": obs, "action": state["action"][slot, :t], "labels": self.labels[slot, :t]}

    def save(self, path: str | Path) -> Path:
        """Write the replay's state plus ``labels`` to one ``.npz``, atomically."""
        state = {**self.replay.state_dict(), "labels": self.labels[: self.num_episodes]}
        return atomic_write(path, lambda f: np.savez(f, **state))

    def load(self, path: str | Path) -> None:
        """Restore a file written by :meth:`save` (refused if its layout differs from this aggregate's)."""
        self.replay.load(path)
        with np.load(path) as saved:
            labels = saved["labels"]
        if labels.shape != (self.num_episodes, *self.labels.shape[1:]):
            raise ValueError(f"{path}: labels {labels.shape} do not fit the {self.num_episodes} stored episodes")
        self.labels[:] = 0.0
        self.labels[: labels.shape[0]] = labels

    def sample(self, batch_size: int, seq_len: int, rng: np.random.Generator,
               burn_in: int = 0) -> tuple[SequenceSample, np.ndarray]:
        """The replay's windows and their labels ``(B, burn_in + seq_len, A)`` (zeros on padding)."""
        sample = self.replay.sample(batch_size, seq_len, rng, burn_in=burn_in)
        steps = sample.start[:, None] - burn_in + np.arange(burn_in + seq_len, dtype=np.int64)[None, :]
        labels = self.labels[sample.episode_index[:, None], np.maximum(steps, 0)]
        labels[steps < 0] = 0.0
        return sample, labels


@torch.no_grad()
def episode_error(policy: ActorPolicy, data: LabelledReplay, slots: Sequence[int]) -> float:
    """The student's action error on whole stored episodes, unrolled as at deployment (from a zero
    memory at the first step, un-augmented images, the executed previous actions): the mean over steps
    of ``||mu(h_t) - a*_t||^2 / A``, the loss's action term without its window sampling.

    On episodes the student has not trained on (DAgger's freshly collected ones, before the update)
    this is a held-out error: far above the training loss, the student memorises its aggregate
    instead of reading the scene."""
    if len(slots) == 0:
        raise ValueError("episode_error needs at least one episode slot")
    dev, total, steps = policy.device, 0.0, 0
    for slot in slots:  # one unroll per episode: no padding enters the mean
        ep = data.episode(slot)
        t = len(ep["action"])
        obs = {k: torch.as_tensor(np.array(ep["obs"][k][:t])[None], device=dev,
                                  dtype=torch.uint8 if k == IMAGE else torch.float32)
               for k in ACTOR_KEYS if k in ep["obs"]}
        action = torch.as_tensor(np.array(ep["action"])[None], dtype=torch.float32, device=dev)
        prev = torch.cat([torch.zeros_like(action[:, :1]), action[:, :-1]], dim=1)
        first = torch.zeros(1, t, dtype=torch.bool, device=dev)
        first[:, 0] = True
        out = policy.unroll(policy.actor, policy.sequence_inputs(obs, prev, first), t, t)
        label = torch.as_tensor(np.array(ep["labels"]), dtype=torch.float32, device=dev)
        total += float(((out.action[0] - label) ** 2).mean(dim=-1).sum())
        steps += t
    return total / steps


def _image_views(policy: ActorPolicy, image: Tensor) -> list[tuple[Tensor, float]]:
    """The augmented image batches the student trains on, each with its loss weight."""
    cfg, gen = policy.cfg, policy.generator
    image = weak_augment(image, cfg, gen)
    if cfg.random_conv > 0 and cfg.strong_aug_mode == "svea":
        strong = apply_random_conv(image, *draw_random_conv(image.shape[0], cfg.random_conv, gen))
        return [(image, cfg.svea_alpha), (strong, cfg.svea_beta)]
    if cfg.random_conv > 0:
        image = random_conv(image, cfg.random_conv, gen)
    return [(image, 1.0)]


def student_loss(policy: ActorPolicy, sample: SequenceSample, labels: np.ndarray, aux_head: nn.Module | None = None,
                 aux_weight: float = 0.0, terms: dict[str, float] | None = None) -> Tensor:
    """The distillation loss (module docstring) of ``policy``'s online actor on one sampled batch.

    Reads only the actor-view keys of ``sample.obs`` (frames ``0 .. S-1``) as inputs, the executed
    actions (as ``prev_action``), the episode-start flags and the train mask. With ``aux_head`` and
    ``aux_weight > 0`` it adds ``aux_weight * L_aux``: the head reads the actor's image features and
    regresses the block's normalised position (:func:`~robo_asym.specs.block_position`), a target only
    (the RL actor's auxiliary loss, :func:`robo_asym.algorithms.learner.aux_loss`). ``terms`` (if given)
    receives each term's value.
    """
    dev = policy.device
    s = labels.shape[1]
    burn_in = int(np.argmax(sample.train_mask.any(axis=0)))
    obs = {k: torch.as_tensor(np.asarray(sample.obs[k][:, :s]), device=dev,
                              dtype=torch.uint8 if k == IMAGE else torch.float32)
           for k in ACTOR_KEYS if k in sample.obs}
    action = torch.as_tensor(sample.action, dtype=torch.float32, device=dev)
    prev = torch.cat([torch.zeros_like(action[:, :1]), action[:, :-1]], dim=1)
    first = torch.as_tensor(sample.is_first[:, :s], device=dev).clone()
    first[:, 0] = True  # the window start is an episode start for the memory (R2D2's zero state)
    mask = torch.as_tensor(sample.train_mask & sample.valid[:, :s], dtype=torch.float32, device=dev)
    count = mask.sum().clamp_min(1.0)
    target = torch.as_tensor(labels, dtype=torch.float32, device=dev)
    views = _image_views(policy, obs[IMAGE]) if IMAGE in obs else [(None, 1.0)]
    use_aux = aux_head is not None and aux_weight > 0 and policy.actor.reads_image
    aux_target = goal = None
    if use_aux:
        if ACHIEVED_GOAL not in sample.obs or STATE not in sample.obs:
            raise ValueError("the auxiliary loss needs the samples' achieved_goal and state; set aux_weight=0 "
                             "to disable")
        goal = torch.as_tensor(np.asarray(block_position(sample.obs[ACHIEVED_GOAL], sample.obs[STATE])[:, :s]),
                               dtype=torch.float32, device=dev)
        aux_target = policy.goal_norm(goal)
    bc, aux, aux_cm = torch.zeros((), device=dev), torch.zeros((), device=dev), torch.zeros((), device=dev)
    for image, weight in views:
        if image is not None:
            obs[IMAGE] = image
        seq = policy.sequence_inputs(obs, prev, first)
        out = policy.unroll(policy.actor, seq, s, burn_in)
        bc = bc + weight * bc_loss(out.action, target, mask, count)
        if use_aux and out.features is not None:
            prediction = aux_head(out.features)
            aux = aux + weight * aux_loss(prediction, aux_target, mask, count)
            aux_cm = aux_cm + weight * aux_error_cm(prediction, goal, policy.goal_norm, mask, count)
    if terms is not None:
        terms["losses/distill"] = float(bc.item())
        if use_aux:
            terms["losses/aux"] = float(aux.item())
            terms["aux/block_error_cm"] = float(aux_cm.item())
    return bc + aux_weight * aux if use_aux else bc
