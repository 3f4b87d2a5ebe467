"""Unit tests for robo_asym.algorithms: AgentConfig and AsymmetricAgent (TD3/DDPG)."""

from __future__ import annotations

import dataclasses
import io
import itertools
import math
import typing
from typing import Any

import numpy as np
import pytest
import torch
from torch import nn

from robo_asym.algorithms import (
    ALGO_KINDS,
    CORE_KINDS,
    CRITIC_KINDS,
    ENCODER_PRECISIONS,
    STRONG_AUG_MODES,
    ActorPolicy,
    AgentConfig,
    AsymmetricAgent,
    Learner,
    NonFiniteLossError,
    batch_to_torch,
)
from robo_asym.algorithms import learner as losses
from robo_asym.algorithms.config import StrongAugMode
from robo_asym.algorithms.kinds import PIXEL_ACTOR_KINDS
from robo_asym.algorithms.policy import randn
from robo_asym.algorithms.unroll import windows
from robo_asym.networks import CORE_KINDS as NET_CORE_KINDS
from robo_asym.networks import CRITIC_KINDS as NET_CRITIC_KINDS
from robo_asym.networks import ENCODER_PRECISIONS as NET_ENCODER_PRECISIONS
from robo_asym.networks import (
    ConvEncoder,
    CoreKind,
    Critic,
    CriticKind,
    EncoderPrecision,
    HistoryEncoder,
    apply_random_conv,
    random_affine,
    random_shift,
)
from robo_asym.networks import random_conv as real_random_conv
from robo_asym.replay import HerBatch
from robo_asym.specs import ACTOR_KEYS, ObsSpec

H = 32
STATE_DIM = 25
SPEC = ObsSpec(image_shape=(H, H, 3), proprio_dim=10, state_dim=STATE_DIM)
STATE_SPEC = ObsSpec(image_shape=None, proprio_dim=10, state_dim=STATE_DIM)
PERCEPT_SPEC = ObsSpec(image_shape=None, proprio_dim=10, state_dim=STATE_DIM, percept_dim=6)
CPU = torch.device("cpu")
# Small networks keep the whole file fast; the architecture is the same as the defaults.
SMALL = dict(encoder_channels=8, feature_dim=16, rnn_hidden_dim=24, mlp_hidden=(32, 32))


# The replay module's batch type: the agent must consume exactly what the loop hands it.
FakeHerBatch = HerBatch


def make_batch(
    seed: int = 0, b: int = 3, burn_in: int = 1, seq_len: int = 4, image: bool = True, state_dim: int = STATE_DIM,
    demo: np.ndarray | None = None, percept_dim: int = 0,
) -> FakeHerBatch:
    """Row 0 starts 2 frames before its episode (padding repeats frame 0, zero actions)."""
    rng = np.random.default_rng(seed)
    s = burn_in + seq_len
    t1 = s + 1
    goal = rng.normal(size=(b, 3)).astype(np.float32)
    obs = {
        "proprio": rng.normal(size=(b, t1, 10)).astype(np.float32),
        "desired_goal": np.repeat(goal[:, None], t1, axis=1),
        "achieved_goal": rng.normal(size=(b, t1, 3)).astype(np.float32),
        "state": rng.normal(size=(b, t1, state_dim)).astype(np.float32),
    }
    if image:
        obs["image"] = rng.integers(0, 256, size=(b, t1, H, H, 3), dtype=np.uint8)
    if percept_dim:
        obs["percept"] = rng.normal(size=(b, t1, percept_dim)).astype(np.float32)
    action = rng.uniform(-1, 1, size=(b, s, 4)).astype(np.float32)
    reward = -(rng.random((b, s)) < 0.5).astype(np.float32)
    is_first = np.zeros((b, t1), dtype=bool)
    valid = np.ones((b, t1), dtype=bool)
    pad = min(2, s - 1)
    valid[0, :pad] = False
    is_first[0, pad] = True
    for key in obs:
        if key != "desired_goal":
            obs[key][0, :pad] = obs[key][0, pad]
    action[0, :pad] = 0.0
    reward[0, :pad] = 0.0
    train_mask = np.zeros((b, s), dtype=bool)
    train_mask[:, burn_in:] = True
    demo = np.zeros(b, dtype=bool) if demo is None else np.asarray(demo, dtype=bool)
    return FakeHerBatch(obs, goal, action, reward, is_first, valid, train_mask, np.zeros(b, dtype=bool), demo)


def make_agent(seed: int = 0, spec: ObsSpec = SPEC, **kw: Any) -> AsymmetricAgent:
    cfg = AgentConfig(**{**SMALL, **kw})
    return AsymmetricAgent(cfg, spec, CPU, torch.Generator().manual_seed(seed))


def params(module: nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return len(a) == len(b) and all(torch.equal(x, y) for x, y in zip(a, b))


def step_obs(batch: FakeHerBatch, t: int) -> dict[str, np.ndarray]:
    return {k: v[:, t] for k, v in batch.obs.items()}


PIXEL_COMBOS = [
    dict(actor=a, critic=c, algo=g)
    for a, c, g in itertools.product((*PIXEL_ACTOR_KINDS, "state"), CRITIC_KINDS, ALGO_KINDS)
] + [
    dict(actor=a, critic=c, algo="td3", critic_share_actor_encoder=True, core="lstm")
    for a, c in itertools.product(("recurrent", "frame-stack"), ("history-state", "history"))
]
STATE_COMBOS = [dict(actor="state", critic="state", algo=g) for g in ALGO_KINDS]
PERCEPT_COMBOS = [
    dict(actor="recurrent-percept", critic=c, algo=g) for c, g in itertools.product(CRITIC_KINDS, ALGO_KINDS)
]
SVEA = dict(random_conv=0.5, strong_aug_mode="svea")
SVEA_COMBOS = [
    dict(actor="recurrent", critic="state", algo="td3", **SVEA),
    dict(actor="frame-stack", critic="history", algo="ddpg", **SVEA),
    dict(actor="state", critic="history-state", algo="td3", **SVEA),
    dict(actor="recurrent", critic="history-state", algo="td3", critic_share_actor_encoder=True, **SVEA),
]


def combo_id(kw: dict[str, Any]) -> str:
    return "-".join(str(v) for v in kw.values())


# ----------------------------------------------------------------------------- updates


@pytest.mark.parametrize(
    "kw,spec",
    [(kw, SPEC) for kw in PIXEL_COMBOS + SVEA_COMBOS] + [(kw, STATE_SPEC) for kw in STATE_COMBOS]
    + [(kw, PERCEPT_SPEC) for kw in PERCEPT_COMBOS],
    ids=[combo_id(kw) for kw in PIXEL_COMBOS + SVEA_COMBOS] + ["stateonly-" + combo_id(kw) for kw in STATE_COMBOS]
    + [combo_id(kw) for kw in PERCEPT_COMBOS],
)
def test_update_every_valid_combination(kw: dict[str, Any], spec: ObsSpec) -> None:
    agent = make_agent(spec=spec, **kw)
    batch = make_batch(image=spec.image_shape is not None, percept_dim=spec.percept_dim)
    agent.update_normalizers(batch.obs)
    actor0, critic0 = params(agent.actor), params(agent.critic)
    actor_t0, critic_t0 = params(agent.actor_target), params(agent.critic_target)
    aux0 = params(agent.aux_head) if agent.aux_head is not None else []

    m = agent.update(batch, update_actor=False)
    assert set(m) >= {"losses/critic", "values/q_mean", "values/target_mean"}
    assert "losses/actor" not in m
    assert all(math.isfinite(v) for v in m.values())
    assert not same(params(agent.critic), critic0), "critic must change"
    assert same(params(agent.actor), actor0), "actor must not change without update_actor"
    assert same(params(agent.actor_target), actor_t0) and same(params(agent.critic_target), critic_t0)
    if agent.aux_head is not None:
        assert same(params(agent.aux_head), aux0)

    critic1 = params(agent.critic)
    m = agent.update(batch, update_actor=True)
    assert all(math.isfinite(v) for v in m.values())
    assert "losses/actor" in m
    assert ("losses/aux" in m) == (kw["actor"] in PIXEL_ACTOR_KINDS) == ("aux/block_error_cm" in m)
    assert not same(params(agent.actor), actor0), "actor must change with update_actor"
    assert not same(params(agent.critic), critic1)
    assert not same(params(agent.actor_target), actor_t0), "targets soft-update with the actor"
    assert not same(params(agent.critic_target), critic_t0)
    if agent.aux_head is not None:
        assert not same(params(agent.aux_head), aux0)
    # clipped TD targets for sparse -1/0 rewards
    assert -1.0 / (1.0 - agent.cfg.gamma) <= m["values/target_mean"] <= 0.0
    assert agent.num_updates == 2 and agent.num_actor_updates == 1


@pytest.mark.parametrize("kw,spec", [({}, SPEC), ({"critic": "history"}, SPEC), ({"actor": "state"}, STATE_SPEC)],
                         ids=["pixel-state-critic", "pixel-history-critic", "stateonly"])
def test_a_frozen_actor_stays_while_the_critic_and_its_target_learn(kw: dict[str, Any], spec: ObsSpec) -> None:
    """The critic warm-up of a fine-tune (TrainConfig.critic_warmup_updates): no actor step, no actor target
    step, and the target critic still follows the critic by Polyak averaging on the actor's schedule."""
    agent = make_agent(spec=spec, tau=0.1, **kw)
    batch = make_batch(image=spec.image_shape is not None)
    agent.update_normalizers(batch.obs)
    actor0, actor_t0, critic_t0 = params(agent.actor), params(agent.actor_target), params(agent.critic_target)
    aux0 = params(agent.aux_head) if agent.aux_head is not None else []
    m0 = agent.update(batch, update_actor=False, actor_frozen=True)
    assert same(params(agent.critic_target), critic_t0)  # off-schedule step: targets wait, as without the freeze
    m = agent.update(batch, update_actor=True, actor_frozen=True)
    assert "losses/actor" not in m and math.isfinite(m["losses/critic"])
    assert same(params(agent.actor), actor0), "a frozen actor must not change"
    assert same(params(agent.actor_target), actor_t0), "nor its target"
    if agent.aux_head is not None:
        assert same(params(agent.aux_head), aux0)
    for p, pt, po in zip(agent.critic.parameters(), agent.critic_target.parameters(), critic_t0):
        torch.testing.assert_close(pt, 0.9 * po + 0.1 * p.detach(), rtol=1e-5, atol=1e-6)
    assert agent.num_updates == 2 and agent.num_actor_updates == 0
    perf = ("perf/encoder_images_fwd", "perf/encoder_images_fwd_bwd")  # the actor's CNN is not run for a step
    assert [m[k] for k in perf] == [m0[k] for k in perf]
    agent.update(batch, update_actor=True)  # the warm-up over: the actor learns again
    assert not same(params(agent.actor), actor0) and agent.num_actor_updates == 1


@pytest.mark.parametrize("actor,spec", [("recurrent", SPEC), ("state", STATE_SPEC),
                                        ("recurrent-percept", PERCEPT_SPEC)])
def test_a_frozen_actor_keeps_the_normalisation_of_what_it_reads(actor: str, spec: ObsSpec) -> None:
    """During a critic warm-up only the critic's own input (the privileged state) is normalised anew; the state
    actor reads the state, so nothing of it moves."""
    agent = make_agent(spec=spec, actor=actor)
    batch = make_batch(image=spec.image_shape is not None, percept_dim=spec.percept_dim)
    agent.update_normalizers(batch.obs)
    before = {k: v.clone() for k, v in agent.policy.normalizers.state_dict().items()}
    agent.update_normalizers(make_batch(seed=1, percept_dim=spec.percept_dim).obs, actor_frozen=True)
    for key, value in agent.policy.normalizers.state_dict().items():
        assert torch.equal(value, before[key]) != (key.startswith("state.") and actor != "state"), key


def test_targets_follow_polyak_averaging() -> None:
    """theta_bar <- (1 - tau) theta_bar + tau theta, at actor updates only."""
    agent = make_agent(tau=0.1)
    batch = make_batch()
    old_actor_t, old_critic_t = params(agent.actor_target), params(agent.critic_target)
    agent.update(batch, update_actor=True)
    pairs = ((agent.actor, agent.actor_target, old_actor_t), (agent.critic, agent.critic_target, old_critic_t))
    for net, tgt, old in pairs:
        for p, pt, po in zip(net.parameters(), tgt.parameters(), old):
            torch.testing.assert_close(pt, 0.9 * po + 0.1 * p.detach(), rtol=1e-5, atol=1e-6)
            assert not pt.requires_grad


def test_resolved_algorithm_settings() -> None:
    td3 = make_agent(algo="td3")
    ddpg = make_agent(algo="ddpg", policy_delay=5, target_noise=0.7)
    assert (td3.num_q, td3.policy_delay, td3.target_noise) == (2, 2, 0.2)
    assert (ddpg.num_q, ddpg.policy_delay, ddpg.target_noise) == (1, 1, 0.0)
    assert len(td3.critic.heads) == 2 and len(ddpg.critic.heads) == 1


@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_state_target_matches_hand_computation(algo: str) -> None:
    """y_t = clip(r_t + gamma * min_j Qbar_j(s_{t+1}, g, mubar(s_{t+1}, g)), -1/(1-gamma), 0).

    TD3 runs with target_noise=0 so the target is deterministic; it must take the min.
    """
    agent = make_agent(actor="state", critic="state", algo=algo, target_noise=0.0, spec=STATE_SPEC)
    batch = make_batch(image=False)
    agent.update_normalizers(batch.obs)
    tb = batch_to_torch(batch, CPU)
    with torch.no_grad():
        s = agent.state_norm(tb.obs["state"])
        g = agent.goal_norm(tb.obs["desired_goal"])
        a_next = agent.actor_target(s[:, 1:], g[:, 1:], (), torch.zeros(3, 5, dtype=torch.bool)).action
        q_next = agent.critic_target(None, s[:, 1:], g[:, 1:], a_next).min(dim=-1).values
        y = (tb.reward + agent.cfg.gamma * q_next).clamp(-1 / (1 - agent.cfg.gamma), 0.0)
        q = agent.critic(None, s[:, :-1], g[:, :-1], tb.action)
        mask = (tb.train_mask & tb.valid[:, :-1] & tb.valid[:, 1:] & ~tb.is_first[:, 1:]).float()
        want_target = float((y * mask).sum() / mask.sum())
        want_loss = sum(float((((q[..., j] - y) ** 2) * mask).sum() / mask.sum()) for j in range(agent.num_q))
    m = agent.update(batch, update_actor=False)
    assert m["values/target_mean"] == pytest.approx(want_target, rel=1e-5)
    assert m["losses/critic"] == pytest.approx(want_loss, rel=1e-5)


def test_burn_in_and_padding_transitions_do_not_enter_the_loss() -> None:
    batch = make_batch(burn_in=2)
    changed = batch._replace(reward=batch.reward.copy())
    changed.reward[:, :2] = -1.0 - changed.reward[:, :2]  # burn-in rewards flipped
    inside = batch._replace(reward=batch.reward.copy())
    inside.reward[:, 3] = -1.0 - inside.reward[:, 3]  # a trained reward flipped
    losses = [make_agent(seed=1).update(b, update_actor=False)["losses/critic"] for b in (batch, changed, inside)]
    assert losses[0] == losses[1]
    assert losses[0] != losses[2]


@pytest.mark.parametrize("actor", ["recurrent", "frame-stack"])
def test_training_sequence_inputs_are_aligned(actor: str) -> None:
    """In update(), step t of the actor sees a_{t-1} (zero at t=0) and the window start is a reset."""
    agent = make_agent(actor=actor, critic="history")
    seen: dict[str, list[torch.Tensor]] = {"prev": [], "first": [], "hist_prev": []}

    def pre(module: nn.Module, args: tuple) -> None:
        seen["prev"].append(args[3])
        seen["first"].append(args[5])

    agent.actor.register_forward_pre_hook(pre)
    agent.critic.history.register_forward_pre_hook(lambda m, args: seen["hist_prev"].append(args[2]))
    batch = make_batch(b=3, burn_in=2, seq_len=3)
    batch.is_first[1, 3] = True  # an episode start inside the window as well
    agent.update(batch, update_actor=True)
    s = batch.action.shape[1]
    prev = torch.cat(seen["prev"], dim=1)
    first = torch.cat(seen["first"], dim=1)
    want_prev = np.concatenate([np.zeros((3, 1, 4), np.float32), batch.action[:, :-1]], axis=1)
    want_first = batch.is_first[:, :s].copy()
    want_first[:, 0] = True
    np.testing.assert_array_equal(prev.numpy(), want_prev)
    np.testing.assert_array_equal(first.numpy(), want_first)
    np.testing.assert_array_equal(torch.cat(seen["hist_prev"][-2:], dim=1).numpy(), want_prev)


def test_encoder_image_counts_match_what_runs() -> None:
    """The analytic encoder_images_per_update equals the images the CNNs actually see."""
    for kw in (
        dict(actor="recurrent", critic="state"),
        dict(actor="recurrent", critic="history-state"),
        dict(actor="frame-stack", critic="history"),
        dict(actor="recurrent", critic="history-state", critic_share_actor_encoder=True),
        dict(actor="recurrent", critic="history-state", freeze_encoder=True),  # the actor's CNN: forward only
        *SVEA_COMBOS,
    ):
        agent = make_agent(**kw)
        counts = {"fwd": 0, "bwd": 0}

        def hook(module: nn.Module, args: tuple, out: torch.Tensor) -> None:
            n = int(np.prod(args[0].shape[:-3]))
            trains = torch.is_grad_enabled() and any(p.requires_grad for p in module.parameters())
            counts["bwd" if trains else "fwd"] += n

        for net in (agent.actor, agent.actor_target, agent.critic, agent.critic_target):
            for mod in net.modules():
                if isinstance(mod, ConvEncoder):
                    mod.register_forward_hook(hook)
        batch = make_batch(b=2, burn_in=2, seq_len=3)
        for update_actor in (False, True):
            counts.update(fwd=0, bwd=0)
            agent.update(batch, update_actor=update_actor)
            want = agent.encoder_images_per_update(2, 6, 2, update_actor)
            assert (counts["fwd"], counts["bwd"]) == (want["forward_only"], want["forward_backward"]), kw
    cheap = make_agent(actor="recurrent", critic="state").encoder_images_per_update(32, 9, 0, False)
    assert cheap == {"forward_only": 32 * 9, "forward_backward": 0}
    svea = make_agent(actor="recurrent", critic="state", **SVEA).encoder_images_per_update(32, 9, 0, True)
    assert svea == {"forward_only": 32 * 9, "forward_backward": 2 * 32 * 8}  # both views of the online frames


def _assert_only_training_images_change(settings: tuple[dict, ...]) -> None:
    """For each agent setting: the actor's encoder trains on images of the batch exactly when the setting leaves
    them unaugmented (``changes`` False), and acting always sees the raw frame."""
    seen: list[torch.Tensor] = []
    batch = make_batch(b=3, seq_len=4)
    raw = torch.from_numpy(batch.obs["image"])
    frames = {f.numpy().tobytes() for f in raw.reshape(-1, *raw.shape[-3:])}
    for setting in settings:
        changes = setting.pop("changes")
        agent = make_agent(**setting)
        agent.actor.encoder.register_forward_hook(lambda m, args, out: seen.append(args[0].clone()))
        seen.clear()
        agent.update(batch, update_actor=True)
        trained = [f.numpy().tobytes() for x in seen for f in x.reshape(-1, *x.shape[-3:])]
        assert trained, "the actor's encoder saw no training image"
        in_batch = [f in frames for f in trained]
        assert (not any(in_batch)) if changes else all(in_batch), setting
        seen.clear()
        agent.act(step_obs(batch, 0), agent.initial_hidden(3), np.ones(3, bool), explore=False)
        assert torch.equal(seen[0].reshape(raw[:, 0].shape), raw[:, 0])  # acting never augments


def test_random_conv_recolours_the_training_images_only() -> None:
    _assert_only_training_images_change(({"augment": False, "random_conv": 0.0, "changes": False},
                                         {"augment": False, "random_conv": 1.0, "changes": True}))
    with pytest.raises(ValueError, match="random_conv must be a probability"):
        AgentConfig(random_conv=2.0)


def test_colour_jitter_relights_the_training_images_only_and_is_refused_where_it_cannot_apply() -> None:
    _assert_only_training_images_change(({"aug_pad": 0, "aug_colour_jitter": 0.0, "changes": False},
                                         {"aug_pad": 0, "aug_colour_jitter": 0.5, "changes": True}))
    # saved only when set: a run without it reads as the same recipe as one saved before the field existed
    assert "aug_colour_jitter" not in AgentConfig().to_dict()
    assert AgentConfig.from_dict(AgentConfig(aug_colour_jitter=0.3).to_dict()).aug_colour_jitter == 0.3
    with pytest.raises(ValueError, match="aug_colour_jitter must be in"):
        AgentConfig(aug_colour_jitter=1.5)
    with pytest.raises(ValueError, match="augment=True"):
        AgentConfig(augment=False, aug_colour_jitter=0.4)
    with pytest.raises(ValueError, match="aug_colour_jitter would corrupt a depth camera"):
        AgentConfig(aug_colour_jitter=0.4).check_image_kind("depth")


def _recorded_update(**aug):
    """One update of a recurrent actor / history-state critic agent with augmentation ``aug``, every CNN's
    input images recorded: (agent, seen, batch, a generator at the update's starting state, raw images, S)."""
    agent = make_agent(actor="recurrent", critic="history-state", **aug)
    history, history_target = agent.critic.history, agent.critic_target.history
    assert history is not None and history_target is not None
    seen = _record_images({"actor": agent.actor.encoder, "actor_target": agent.actor_target.encoder,
                           "critic": history.encoder, "critic_target": history_target.encoder})
    batch = make_batch(b=4, burn_in=1, seq_len=3)
    g = torch.Generator()
    g.set_state(agent.generator.get_state())
    agent.update(batch, update_actor=True)
    raw = torch.from_numpy(batch.obs["image"])
    return agent, seen, batch, g, raw, raw.shape[1] - 1


@pytest.mark.parametrize("tilt", [0.0, 6.0])
def test_rotation_zoom_and_tilt_reach_every_network_before_the_shift_in_the_documented_draw_order(tilt) -> None:
    """aug_rotate_deg / aug_zoom / aug_tilt_deg: every CNN, targets included, trains on shift(affine(x));
    act() never augments."""
    agent, seen, batch, g, raw, s = _recorded_update(aug_rotate_deg=10.0, aug_zoom=0.1, aug_tilt_deg=tilt)
    warped = random_affine(raw, 10.0, 0.1, g, tilt_deg=tilt)
    after_affine = g.get_state()
    want = random_shift(warped, agent.cfg.aug_pad, g)
    g_shift_only = torch.Generator()
    g_shift_only.set_state(after_affine)
    assert not torch.equal(want, random_shift(raw, agent.cfg.aug_pad, g_shift_only))  # the warp is visible
    randn(g, (4, s, 4), CPU)  # the target smoothing noise
    assert torch.equal(g.get_state(), agent.generator.get_state()), "the generator draws changed"
    for name in ("actor_target", "critic_target"):
        assert torch.equal(torch.cat(seen[name], dim=1), want), name
    for name in ("actor", "critic"):
        assert torch.equal(torch.cat(seen[name], dim=1), want[:, :s]), name
    for network in seen.values():
        network.clear()
    agent.act(step_obs(batch, 0), agent.initial_hidden(4), np.ones(4, bool), explore=False)
    assert torch.equal(seen["actor"][0].reshape(raw[:, 0].shape), raw[:, 0])  # acting never augments


def test_warm_start_takes_the_named_weights_and_the_normalisers() -> None:
    from robo_asym.algorithms.policy import actor_mismatch

    source = make_agent(seed=1, actor="recurrent")
    with torch.no_grad():  # make the target differ from the online actor, and the normalisers non-trivial
        for p in source.actor_target.parameters():
            p.add_(0.5)
    source.policy.update_normalizers({k: v.reshape(-1, *v.shape[2:]) for k, v in make_batch().obs.items()})
    state = source.state_dict()
    for weights, want in (("online", source.actor), ("target", source.actor_target)):
        dest = make_agent(seed=2, actor="recurrent")
        dest.policy.warm_start(state, weights)
        for net in (dest.actor, dest.actor_target):
            for (name, got), ref in zip(net.state_dict().items(), want.state_dict().values(), strict=True):
                assert torch.equal(got, ref), (weights, name)
        for (name, got), ref in zip(dest.policy.normalizers.state_dict().items(),
                                    source.policy.normalizers.state_dict().values(), strict=True):
            assert torch.equal(got, ref), name
    with pytest.raises(ValueError, match="unknown actor weights"):
        make_agent().policy.warm_start(state, "best")
    cfg, spec = source.cfg, source.obs_spec
    assert actor_mismatch(cfg, spec, cfg, spec) == []
    # only what changes the actor's weights or inputs counts: a critic setting does not
    assert actor_mismatch(cfg, spec, dataclasses.replace(cfg, critic="history", critic_lr=1e-4), spec) == []
    assert actor_mismatch(cfg, spec, dataclasses.replace(cfg, norm_clip=3.0), spec) == ["norm_clip: 5.0 vs 3.0"]
    assert actor_mismatch(cfg, spec, dataclasses.replace(cfg, actor="frame-stack"), spec) == [
        "actor: 'recurrent' vs 'frame-stack'"]
    stacked = dataclasses.replace(cfg, actor="frame-stack")
    assert actor_mismatch(stacked, spec, dataclasses.replace(stacked, rnn_hidden_dim=7), spec) == []
    wider = dataclasses.replace(spec, goal_dim=spec.goal_dim + 1)
    assert actor_mismatch(cfg, spec, cfg, wider) == [f"goal_dim: {spec.goal_dim} vs {spec.goal_dim + 1}"]


# ----------------------------------------------------------------------------- SVEA (Hansen, Su & Wang 2021)


def _record_images(modules: dict[str, nn.Module]) -> dict[str, list[torch.Tensor]]:
    seen: dict[str, list[torch.Tensor]] = {name: [] for name in modules}
    for name, module in modules.items():
        module.register_forward_hook(lambda m, args, out, name=name: seen[name].append(args[0].clone()))
    return seen


@pytest.mark.parametrize("mode", STRONG_AUG_MODES)
def test_strong_aug_mode_routes_the_views_and_keeps_the_draws(mode: StrongAugMode) -> None:
    """"all": every CNN, targets included, sees conv(shift(x)); "svea": the targets see shift(x) and the
    online networks [shift(x); conv(shift(x))] over frames 0..S-1. The same draws, in the documented order."""
    assert AgentConfig().strong_aug_mode == "all"
    agent, seen, batch, g, raw, s = _recorded_update(random_conv=0.5, strong_aug_mode=mode)
    shifted = random_shift(raw, agent.cfg.aug_pad, g)
    if mode == "all":
        conv = real_random_conv(shifted, 0.5, g)
        want_target, want_online = conv, conv[:, :s]
        assert not torch.equal(conv, shifted)
    else:
        conv = real_random_conv(shifted[:, :s], 0.5, g)
        want_target, want_online = shifted, torch.cat([shifted[:, :s], conv])
        assert not torch.equal(conv, shifted[:, :s])
    randn(g, (4, s, 4), CPU)  # the target smoothing noise
    assert torch.equal(g.get_state(), agent.generator.get_state()), "the generator draws changed"
    for name, want in (("actor_target", want_target), ("critic_target", want_target),
                       ("actor", want_online), ("critic", want_online)):
        assert torch.equal(torch.cat(seen[name], dim=1), want), name


@pytest.mark.parametrize("critic,update_actor,convolved", [("state", False, False), ("state", True, True),
                                                           ("history", False, True)])
def test_svea_draws_every_update_and_convolves_only_for_online_image_networks(
    critic: str, update_actor: bool, convolved: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A state critic's critic-only update reads no recoloured image: the convolution is skipped, not its draws."""
    calls: list[tuple[int, ...]] = []

    def spy(images: torch.Tensor, chosen: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        calls.append(tuple(images.shape))
        return apply_random_conv(images, chosen, weight)

    monkeypatch.setattr(losses, "apply_random_conv", spy)
    agent = make_agent(critic=critic, **SVEA)
    batch = make_batch()
    g = torch.Generator()
    g.set_state(agent.generator.get_state())
    agent.update(batch, update_actor=update_actor)
    raw = torch.from_numpy(batch.obs["image"])
    s = raw.shape[1] - 1
    assert calls == ([(3, s, H, H, 3)] if convolved else [])
    real_random_conv(random_shift(raw, agent.cfg.aug_pad, g), 0.5, g)
    randn(g, (3, s, 4), CPU)
    assert torch.equal(g.get_state(), agent.generator.get_state())


def _garbled(images: torch.Tensor, chosen: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """The random convolution of the same draws, then every pixel inverted: a different strong view."""
    return 255 - apply_random_conv(images, chosen, weight)


@pytest.mark.parametrize("critic", ["state", "history-state"])
def test_svea_td_target_ignores_the_strong_augmentation(critic: str, monkeypatch: pytest.MonkeyPatch) -> None:
    batch = make_batch()

    def run(mode: str, garble: bool) -> tuple[list[dict[str, float]], list[torch.Tensor], list[torch.Tensor]]:
        with monkeypatch.context() as patch:
            if garble:
                patch.setattr(losses, "apply_random_conv", _garbled)
                patch.setattr(losses, "random_conv", lambda images, prob, g: 255 - real_random_conv(images, prob, g))
            agent = make_agent(seed=2, critic=critic, random_conv=1.0, strong_aug_mode=mode)
            agent.update_normalizers(batch.obs)
            metrics = [agent.update(batch, update_actor=i == 1) for i in range(2)]
        return metrics, params(agent.actor), params(agent.critic)

    m_all, m_all_garbled = run("all", False)[0], run("all", True)[0]
    assert m_all[0]["values/target_mean"] != m_all_garbled[0]["values/target_mean"]  # "all": targets read it
    (m, actor, critic_p), (m_g, actor_g, critic_g) = run("svea", False), run("svea", True)
    assert [x["values/target_mean"] for x in m] == [x["values/target_mean"] for x in m_g]
    assert not same(actor, actor_g), "the actor must train on the strong view"
    if critic == "state":  # it reads no image: its whole update ignores the strong view
        assert m[1]["losses/critic"] == m_g[1]["losses/critic"] and same(critic_p, critic_g)
    else:  # an image critic trains on both views, against the same target
        assert m[0]["losses/critic"] != m_g[0]["losses/critic"] and not same(critic_p, critic_g)


def test_svea_online_losses_weigh_the_views(monkeypatch: pytest.MonkeyPatch) -> None:
    """L = alpha L(shift(x)) + beta L(conv(shift(x))) for the actor, aux and BC terms; with conv = identity
    and alpha + beta = 1 the update is the shift-only (DrQ) one."""
    batch = make_batch(demo=[True, False, True])

    def run(**kw: Any) -> tuple[dict[str, float], AsymmetricAgent]:
        agent = make_agent(seed=5, target_noise=0.0, **{"bc_weight": 1.0, "bc_q_filter": False, **kw})
        agent.update_normalizers(batch.obs)
        return agent.update(batch, update_actor=True), agent

    svea = dict(random_conv=1.0, strong_aug_mode="svea")
    plain = run()[0]  # random_conv 0: the shift-only view alone
    strong = run(**svea, svea_alpha=0.0, svea_beta=1.0)[0]
    both = run(**svea, svea_alpha=1.0, svea_beta=1.0)[0]
    half = run(**svea)[0]
    for key in ("losses/actor", "losses/aux", "losses/bc"):
        assert both[key] - strong[key] == pytest.approx(plain[key], rel=1e-4, abs=1e-6), key
        assert half[key] == pytest.approx(0.5 * both[key], rel=1e-5), key
        assert strong[key] != pytest.approx(plain[key], rel=1e-3), key
    monkeypatch.setattr(losses, "apply_random_conv", lambda images, chosen, weight: images)
    for q_filter in (False, True):
        want, base = run(bc_q_filter=q_filter)
        got, agent = run(**svea, svea_alpha=0.25, svea_beta=0.75, bc_q_filter=q_filter)
        for key, value in want.items():
            if not key.startswith("perf/"):  # the image counts double
                assert got[key] == pytest.approx(value, rel=1e-5, abs=1e-7), key
        for p, q in zip(params(agent.actor) + params(agent.critic), params(base.actor) + params(base.critic)):
            torch.testing.assert_close(p, q)


# ----------------------------------------------------------------------------- information flow


def collect_inputs(modules: list[nn.Module]) -> tuple[list[torch.Tensor], list[Any]]:
    """Record every tensor that reaches forward() of any submodule of ``modules``."""
    seen: list[torch.Tensor] = []
    handles = []

    def flatten(x: Any) -> None:
        if isinstance(x, torch.Tensor):
            seen.append(x)
        elif isinstance(x, (tuple, list)):
            for y in x:
                flatten(y)
        elif isinstance(x, dict):
            for y in x.values():
                flatten(y)

    def pre(module: nn.Module, args: tuple, kwargs: dict) -> None:
        flatten(args)
        flatten(kwargs)

    for m in modules:
        for sub in m.modules():
            handles.append(sub.register_forward_pre_hook(pre, with_kwargs=True))
    return seen, handles


@pytest.mark.parametrize("actor", ["recurrent", "frame-stack", "state"])
def test_state_critic_never_receives_images(actor: str) -> None:
    agent = make_agent(actor=actor, critic="state")
    assert not any(isinstance(m, ConvEncoder) for m in agent.critic.modules())
    seen, _ = collect_inputs([agent.critic, agent.critic_target])
    batch = make_batch()
    agent.update(batch, update_actor=True)
    agent.critic_value({k: v[:1] for k, v in batch.obs.items()}, batch.action[:1])
    assert len(seen) > 10, "hooks must have fired"
    for x in seen:
        assert x.dtype != torch.uint8 and x.dim() <= 3, f"image-like tensor {tuple(x.shape)} reached the state critic"
        assert x.shape[-1] in {STATE_DIM, 3, 4, STATE_DIM + 7, 32}, tuple(x.shape)
    widths = {x.shape[-1] for x in seen}
    assert STATE_DIM + 3 + 4 in widths  # the head input is [s, g, a] and nothing else


@pytest.mark.parametrize("actor", ["recurrent", "frame-stack"])
@pytest.mark.parametrize("critic", ["state", "history-state"])
def test_pixel_actor_never_receives_state(actor: str, critic: str) -> None:
    agent = make_agent(actor=actor, critic=critic)
    normalised_states: list[torch.Tensor] = []
    agent.state_norm.register_forward_hook(lambda m, a, out: normalised_states.append(out))
    seen, _ = collect_inputs([agent.actor, agent.actor_target])
    batch = make_batch()
    tb = batch_to_torch(batch, CPU)
    agent.update(tb, update_actor=True)
    assert normalised_states, "the critic's state input must have been computed"
    assert len(seen) > 10
    forbidden = [tb.obs["state"], tb.obs["achieved_goal"], *normalised_states]
    ptrs = {x.untyped_storage().data_ptr() for x in forbidden}
    for x in seen:
        assert x.shape[-1] != STATE_DIM, f"state-sized tensor {tuple(x.shape)} reached the pixel actor"
        assert x.untyped_storage().data_ptr() not in ptrs, "a privileged tensor reached the pixel actor"
    # act(): privileged keys full of NaN must not matter (they are not read at all)
    obs = step_obs(batch, 0)
    obs["state"] = np.full_like(obs["state"], np.nan)
    obs["achieved_goal"] = np.full_like(obs["achieved_goal"], np.nan)
    action, _ = agent.act(obs, agent.initial_hidden(3), np.ones(3, dtype=bool), explore=False)
    assert np.isfinite(action).all()


def test_recurrent_act_depends_on_history_and_resets_at_first() -> None:
    agent = make_agent(actor="recurrent")
    batch = make_batch(b=2, burn_in=0, seq_len=3)
    obs = {k: v.copy() for k, v in batch.obs.items()}
    obs["image"][1, :3] = obs["image"][0, :3]
    obs["proprio"][1] = obs["proprio"][0]
    obs["desired_goal"][1] = obs["desired_goal"][0]
    obs["image"][1, :2] = 255 - obs["image"][1, :2]  # row 1: different early frames, same last frame
    first = np.array([True, True])
    hidden = agent.initial_hidden(2)
    for t in range(3):
        action, hidden = agent.act({k: v[:, t] for k, v in obs.items()}, hidden, first, explore=False)
        first = np.array([False, False])
    assert not np.allclose(action[0], action[1], atol=1e-5), "output must depend on earlier frames"
    # reset: a long history followed by first=True equals a fresh episode
    fresh, _ = agent.act({k: v[:, 0] for k, v in obs.items()}, agent.initial_hidden(2), np.ones(2, bool), explore=False)
    reset, _ = agent.act({k: v[:, 0] for k, v in obs.items()}, hidden, np.ones(2, bool), explore=False)
    np.testing.assert_array_equal(fresh, reset)
    partial, _ = agent.act({k: v[:, 0] for k, v in obs.items()}, hidden, np.array([True, False]), explore=False)
    np.testing.assert_array_equal(partial[0], fresh[0])
    assert not np.allclose(partial[1], fresh[1])


def test_act_exploration_noise_and_state_actor() -> None:
    agent = make_agent(actor="recurrent", explore_noise=0.5)
    batch = make_batch()
    obs, first = step_obs(batch, 0), np.ones(3, dtype=bool)
    greedy, _ = agent.act(obs, agent.initial_hidden(3), first, explore=False)
    greedy2, _ = agent.act(obs, agent.initial_hidden(3), first, explore=False)
    noisy, h = agent.act(obs, agent.initial_hidden(3), first, explore=True)
    assert greedy.shape == (3, 4) and greedy.dtype == np.float32
    np.testing.assert_array_equal(greedy, greedy2)
    assert not np.allclose(greedy, noisy) and np.abs(noisy).max() <= 1.0
    np.testing.assert_array_equal(h.prev_action.numpy(), noisy)  # executed action is remembered
    # random_eps = 1: with the same noise draws, every exploring action is replaced by a uniform one
    rand = make_agent(actor="recurrent", explore_noise=0.5, random_eps=1.0)
    for a in (agent, rand):
        a.generator.manual_seed(11)
    noisy, _ = agent.act(obs, agent.initial_hidden(3), first, explore=True)
    r, h = rand.act(obs, rand.initial_hidden(3), first, explore=True)
    assert np.abs(r).max() <= 1.0 and (r != noisy).all()
    np.testing.assert_array_equal(h.prev_action.numpy(), r)
    oracle = make_agent(actor="state", spec=STATE_SPEC)
    oracle_obs = {"state": obs["state"], "desired_goal": obs["desired_goal"]}
    a, h = oracle.act(oracle_obs, oracle.initial_hidden(3), first, False)
    assert a.shape == (3, 4) and h.actor == ()
    with pytest.raises(ValueError):
        agent.act(obs, agent.initial_hidden(2), first, explore=False)


@pytest.mark.parametrize("random_eps", [0.0, 0.3, 1.0])
def test_act_replaces_a_random_eps_share_of_exploring_actions_by_uniform_ones(random_eps: float) -> None:
    """Without Gaussian noise an exploring action is the greedy one unless it was replaced, whole
    (all action dimensions), by a uniform draw on [-1, 1]^A, with probability random_eps per row."""
    agent = make_agent(actor="recurrent", explore_noise=0.0, random_eps=random_eps)
    obs3 = step_obs(make_batch(), 0)
    obs = {k: np.repeat(v, 50, axis=0) for k, v in obs3.items()}  # 150 episodes
    first = np.ones(150, dtype=bool)
    greedy, _ = agent.act(obs, agent.initial_hidden(150), first, explore=False)
    replaced, uniform = [], []
    for _ in range(8):
        a, _ = agent.act(obs, agent.initial_hidden(150), first, explore=True)
        differs = a != greedy
        np.testing.assert_array_equal(differs.any(axis=1), differs.all(axis=1))  # whole rows are replaced
        replaced.append(differs.any(axis=1))
        uniform.append(a[differs.any(axis=1)])
    share = float(np.concatenate(replaced).mean())  # 1200 rows
    if random_eps in (0.0, 1.0):
        assert share == random_eps
    else:
        assert abs(share - random_eps) < 0.05
    if random_eps > 0:
        u = np.concatenate(uniform).ravel()
        assert np.abs(u).max() <= 1.0 and abs(u.mean()) < 0.1 and (u < -0.9).any() and (u > 0.9).any()


def test_update_normalizers_routes_keys() -> None:
    agent = make_agent()
    batch = make_batch()
    agent.update_normalizers({"proprio": batch.obs["proprio"], "image": batch.obs["image"]})
    assert agent.proprio_norm.count.item() == 3 * 6 and agent.goal_norm.count.item() == 0
    agent.update_normalizers({"desired_goal": batch.obs["desired_goal"], "achieved_goal": batch.obs["achieved_goal"]})
    assert agent.goal_norm.count.item() == 2 * 3 * 6
    agent.update_normalizers({"state": batch.obs["state"]})
    assert agent.state_norm.count.item() == 3 * 6
    with pytest.raises(ValueError, match="expected some of"):
        agent.update_normalizers({"image": batch.obs["image"]})


def test_critic_value_along_an_episode() -> None:
    variants = (dict(critic="state"), dict(critic="history-state"),
                dict(critic="history", critic_share_actor_encoder=True))
    for kw in variants:
        agent = make_agent(**kw)
        batch = make_batch(b=1, burn_in=0, seq_len=6)
        obs = {k: v[:, 2:] for k, v in batch.obs.items()}  # the episode from its first frame
        q = agent.critic_value(obs, batch.action[:, 2:])
        assert q.shape == (4,) and q.dtype == np.float32 and np.isfinite(q).all()
        if kw["critic"] == "state":
            tb = batch_to_torch(batch, CPU)
            with torch.no_grad():
                ref = agent.critic(None, agent.state_norm(tb.obs["state"][:, 2:-1]),
                                   agent.goal_norm(tb.obs["desired_goal"][:, 2:-1]), tb.action[:, 2:])[0, :, 0]
            np.testing.assert_allclose(q, ref.numpy(), rtol=1e-6)


# ----------------------------------------------------------------------------- robustness


def test_nonfinite_reward_raises_before_any_step() -> None:
    agent = make_agent()
    batch = make_batch()
    batch.reward[1, 3] = np.nan
    critic0 = params(agent.critic)
    exp_avg_before = len(agent.critic_opt.state)
    with pytest.raises(NonFiniteLossError) as info:
        agent.update(batch, update_actor=True)
    assert info.value.name == "losses/critic"
    assert same(params(agent.critic), critic0)
    assert len(agent.critic_opt.state) == exp_avg_before == 0
    assert agent.num_updates == 0


def test_nonfinite_actor_and_aux_losses_are_named_and_block_the_actor_step() -> None:
    agent = make_agent(actor="recurrent", critic="state")
    batch = make_batch()
    actor0 = params(agent.actor)
    # Q(s, g, pi(h)) is the only critic call whose action input carries gradient.
    handle = agent.critic.register_forward_hook(
        lambda m, args, out: out * float("nan") if args[3].requires_grad else None
    )
    with pytest.raises(NonFiniteLossError) as info:
        agent.update(batch, update_actor=True)
    assert info.value.name == "losses/actor"
    assert same(params(agent.actor), actor0)
    handle.remove()
    # a history critic reads no state, so the block's position in the state reaches the auxiliary target only
    agent = make_agent(actor="recurrent", critic="history")
    actor0 = params(agent.actor)
    bad = make_batch()
    bad.obs["state"][2, 3, 3] = np.nan  # the block's x
    with pytest.raises(NonFiniteLossError) as info:
        agent.update(bad, update_actor=True)
    assert info.value.name == "losses/aux"
    assert same(params(agent.actor), actor0)
    unread = make_batch()
    unread.obs["achieved_goal"][:] = np.nan  # not the target on tasks with an object (peek_push: the hidden pad)
    assert math.isfinite(agent.update(unread, update_actor=True)["losses/aux"])
    assert math.isfinite(agent.update(batch, update_actor=True)["losses/actor"])


def test_bad_batch_shapes_raise_value_error() -> None:
    agent = make_agent()
    batch = make_batch()
    with pytest.raises(ValueError, match="reward"):
        agent.update(batch._replace(reward=batch.reward[:, :-1]), update_actor=False)
    with pytest.raises(ValueError, match="train_mask has no True"):
        agent.update(batch._replace(train_mask=np.zeros_like(batch.train_mask)), update_actor=False)
    obs = dict(batch.obs)
    del obs["image"]
    with pytest.raises(ValueError, match="image"):
        agent.update(batch._replace(obs=obs), update_actor=False)


def test_determinism_same_seed_same_results() -> None:
    def run(seed: int) -> tuple[list[dict[str, float]], list[torch.Tensor], np.ndarray]:
        agent = make_agent(seed=seed, actor="recurrent", critic="history-state")
        batch = make_batch()
        agent.update_normalizers(batch.obs)
        metrics = [agent.update(batch, update_actor=i % 2 == 1) for i in range(3)]
        a, _ = agent.act(step_obs(batch, 0), agent.initial_hidden(3), np.ones(3, bool), explore=True)
        return metrics, params(agent.actor) + params(agent.critic), a

    m1, p1, a1 = run(0)
    m2, p2, a2 = run(0)
    m3, p3, _ = run(1)
    assert m1 == m2 and same(p1, p2)
    np.testing.assert_array_equal(a1, a2)
    assert m1 != m3 and not same(p1, p3)


def test_construction_does_not_touch_the_global_rng() -> None:
    torch.manual_seed(123)
    before = torch.get_rng_state()
    agent = make_agent(critic="history-state")
    agent.update(make_batch(), update_actor=True)
    assert torch.equal(before, torch.get_rng_state())


# ----------------------------------------------------------------------------- checkpoint / export


@pytest.mark.parametrize("kw", [dict(actor="recurrent", critic="history-state", core="lstm"),
                                dict(actor="frame-stack", critic="state")])
def test_checkpoint_roundtrip_reproduces_actions_and_updates(kw: dict[str, Any]) -> None:
    agent = make_agent(seed=0, **kw)
    batch = make_batch()
    agent.update_normalizers(batch.obs)
    for i in range(2):
        agent.update(batch, update_actor=i == 1)
    buf = io.BytesIO()
    torch.save(agent.state_dict(), buf)
    buf.seek(0)
    fresh = make_agent(seed=99, **kw)
    fresh.load_state_dict(torch.load(buf, weights_only=False))

    def rollout(a: AsymmetricAgent) -> np.ndarray:
        hidden, out = a.initial_hidden(3), []
        for t in range(4):
            act, hidden = a.act(step_obs(batch, t), hidden, batch.is_first[:, t] | (t == 0), explore=False)
            out.append(act)
        return np.stack(out)

    np.testing.assert_array_equal(rollout(agent), rollout(fresh))
    agent.generator.manual_seed(5)
    fresh.generator.manual_seed(5)
    for _ in range(2):  # optimiser states too: the parameters after a step must agree
        assert agent.update(batch, update_actor=True) == fresh.update(batch, update_actor=True)
        assert same(params(agent.actor), params(fresh.actor)) and same(params(agent.critic), params(fresh.critic))
    np.testing.assert_array_equal(rollout(agent), rollout(fresh))
    with pytest.raises(ValueError, match="aux_weight"):
        make_agent(**kw, aux_weight=0.5).load_state_dict(agent.state_dict())


@pytest.mark.parametrize("actor,core,head", [
    ("recurrent", "gru", "flatten"), ("recurrent", "lstm", "flatten"), ("frame-stack", "gru", "flatten"),
    ("recurrent", "gru", "spatial-softmax"),
])
def test_traced_export_matches_act(actor: str, core: str, head: str) -> None:
    agent = make_agent(actor=actor, core=core, encoder_head=head, critic="history-state")
    batch = make_batch(seed=3, b=2)
    agent.update_normalizers(batch.obs)
    agent.update(batch, update_actor=True)
    exported = agent.actor_for_export()
    assert not any(p.requires_grad for p in exported.parameters())
    hidden0 = agent.initial_hidden(2)
    first0 = torch.ones(2, dtype=torch.bool)
    o = step_obs(batch, 0)
    example = (torch.from_numpy(o["image"]), torch.from_numpy(o["proprio"]), torch.from_numpy(o["desired_goal"]),
               hidden0.prev_action, hidden0.actor, first0)
    with torch.no_grad():
        traced = torch.jit.trace(exported, example, check_trace=False)
    hidden, ex_hidden, prev = agent.initial_hidden(2), hidden0.actor, hidden0.prev_action
    for t in range(5):
        first = np.array([t == 0, t in (0, 3)])
        o = step_obs(batch, t)
        a_act, hidden = agent.act(o, hidden, first, explore=False)
        with torch.no_grad():
            a_tr, ex_hidden = traced(torch.from_numpy(o["image"]), torch.from_numpy(o["proprio"]),
                                     torch.from_numpy(o["desired_goal"]), prev, ex_hidden, torch.from_numpy(first))
        prev = a_tr
        np.testing.assert_allclose(a_tr.numpy(), a_act, atol=1e-5)
    # the deployable module holds (copies of) the normalisers
    assert torch.equal(exported.proprio_norm.mean_f32, agent.proprio_norm.mean_f32)
    with pytest.raises(ValueError, match="cannot be exported"):
        make_agent(actor="state").actor_for_export()


@pytest.mark.parametrize("actor", ["recurrent", "state"])
def test_target_weights_act_with_the_polyak_averaged_actor(actor: str) -> None:
    agent = make_agent(actor=actor)
    batch = make_batch(seed=4, b=2)
    agent.update_normalizers(batch.obs)
    for _ in range(3):
        agent.update(batch, update_actor=True)

    def rollout(a: AsymmetricAgent, weights: str) -> np.ndarray:
        hidden, out = a.initial_hidden(2), []
        for t in range(4):
            act, hidden = a.act(step_obs(batch, t), hidden, np.array([t == 0, t == 0]), False, weights=weights)
            out.append(act)
        return np.stack(out)

    online, target = rollout(agent, "online"), rollout(agent, "target")
    assert not np.allclose(online, target)  # tau < 1: the average lags the trained weights
    averaged = make_agent(seed=7, actor=actor)
    averaged.load_state_dict(agent.state_dict())
    averaged.actor.load_state_dict(agent.actor_target.state_dict())
    np.testing.assert_array_equal(target, rollout(averaged, "online"))
    if actor == "recurrent":
        exported = agent.actor_for_export("target")
        o, h = step_obs(batch, 0), agent.initial_hidden(2)
        with torch.no_grad():
            a_ex, _ = exported(torch.from_numpy(o["image"]), torch.from_numpy(o["proprio"]),
                               torch.from_numpy(o["desired_goal"]), h.prev_action, h.actor, torch.ones(2, dtype=bool))
        np.testing.assert_allclose(a_ex.numpy(), target[0], atol=1e-6)
    with pytest.raises(ValueError, match=r"unknown actor weights 'ema'; valid: \['online', 'target'\]"):
        agent.act(step_obs(batch, 0), agent.initial_hidden(2), np.ones(2, bool), False, weights="ema")


@pytest.mark.parametrize("critic", ["state", "history"])
def test_bfloat16_encoders_follow_float32_and_export_in_float32(critic: str) -> None:
    kw = dict(critic=critic, aux_weight=0.5)
    f32, b16 = make_agent(**kw), make_agent(**kw, encoder_precision="bfloat16")
    encoders = [m for m in itertools.chain(b16.actor.modules(), b16.critic.modules(),
                                           b16.actor_target.modules(), b16.critic_target.modules())
                if isinstance(m, ConvEncoder)]
    assert len(encoders) == (2 if critic == "state" else 4) and {m.precision for m in encoders} == {"bfloat16"}
    batch = make_batch(seed=6, b=3)
    for agent in (f32, b16):
        agent.update_normalizers(batch.obs)
    obs, hidden = step_obs(batch, 0), f32.initial_hidden(3)
    a32, _ = f32.act(obs, hidden, np.ones(3, bool), False)
    a16, _ = b16.act(obs, hidden, np.ones(3, bool), False)
    assert not np.array_equal(a32, a16)  # the convs really ran in bfloat16 ...
    np.testing.assert_allclose(a16, a32, atol=0.05)  # ... close to float32 (same initial weights)
    feats = b16.actor.encoder(torch.from_numpy(obs["image"]))
    assert feats.dtype == torch.float32
    m16, m32 = b16.update(batch, update_actor=True), f32.update(batch, update_actor=True)
    for k in ("losses/critic", "losses/actor", "losses/aux"):
        assert math.isfinite(m16[k]) and m16[k] == pytest.approx(m32[k], rel=0.1, abs=1e-3), k
    grads = [p.grad for p in b16.actor.encoder.parameters()]
    assert all(g is not None and g.dtype == torch.float32 and torch.isfinite(g).all() for g in grads)
    exported = b16.actor_for_export()
    assert {m.precision for m in exported.modules() if isinstance(m, ConvEncoder)} == {"float32"}
    assert b16.actor.encoder.precision == "bfloat16"  # the agent's own actor is untouched
    with pytest.raises(ValueError, match="encoder_precision='float16' is unknown"):
        AgentConfig(encoder_precision="float16")


# ----------------------------------------------------------------------------- config


def test_kind_tuples_agree_between_config_and_networks() -> None:
    assert CRITIC_KINDS == NET_CRITIC_KINDS and CORE_KINDS == NET_CORE_KINDS
    assert ENCODER_PRECISIONS == NET_ENCODER_PRECISIONS
    # defined once: the config re-exports the networks' tuples, each derived from its Literal type
    assert CRITIC_KINDS is NET_CRITIC_KINDS and CORE_KINDS is NET_CORE_KINDS
    assert ENCODER_PRECISIONS is NET_ENCODER_PRECISIONS
    assert STRONG_AUG_MODES == typing.get_args(StrongAugMode) == ("all", "svea")
    for kinds, literal in ((CRITIC_KINDS, CriticKind), (CORE_KINDS, CoreKind), (ENCODER_PRECISIONS, EncoderPrecision)):
        assert kinds == typing.get_args(literal)


def test_config_roundtrip_and_every_field_documented() -> None:
    import inspect

    cfg = AgentConfig(mlp_hidden=[64, 64], encoder_strides=[2, 1, 1, 1])  # lists accepted
    assert cfg.mlp_hidden == (64, 64) and hash(cfg)
    assert AgentConfig.from_dict(cfg.to_dict()) == cfg
    src = inspect.getsource(AgentConfig)
    for f in dataclasses.fields(AgentConfig):
        after = src.split(f"\n    {f.name}:", 1)[1].split("\n", 2)
        assert after[1].strip().startswith('"""'), f"field {f.name} lacks a docstring line"
    with pytest.raises(ValueError, match="valid fields"):
        AgentConfig.from_dict({"gama": 0.9})


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(actor="pixels"), r"choose one of \('recurrent', 'frame-stack', 'state', 'recurrent-percept'\)"),
        (dict(critic="q"), r"choose one of \('state', 'history-state', 'history'\)"),
        (dict(algo="sac"), r"choose one of \('td3', 'ddpg'\)"),
        (dict(core="rnn"), r"choose one of \('gru', 'lstm'\)"),
        (dict(frame_stack=0), "frame_stack"),
        (dict(policy_delay=0), "policy_delay"),
        (dict(gamma=1.0), "gamma"),
        (dict(tau=0.0), "tau"),
        (dict(encoder_strides=(3,)), "encoder_strides"),
        (dict(actor_lr=-1.0), "actor_lr"),
        (dict(random_eps=2.0), "random_eps"),
        (dict(aux_weight=-1.0), "aux_weight"),
        (dict(bc_weight=-1.0), "bc_weight"),
        (dict(critic="state", critic_share_actor_encoder=True), "history critics only"),
        (dict(actor="state", critic="history", critic_share_actor_encoder=True), "pixel actor"),
        (dict(strong_aug_mode="drac"), r"choose one of \('all', 'svea'\)"),
        (dict(strong_aug_mode="svea"), r"strong_aug_mode='svea' needs .*random_conv > 0"),
        (dict(strong_aug_mode="svea", random_conv=0.5, svea_beta=0.0), r"svea_beta > 0"),
        (dict(strong_aug_mode="svea", random_conv=0.5, actor="state", critic="state"), "reads images"),
        (dict(svea_alpha=-0.5), "svea_alpha must be >= 0"),
        (dict(encoder_head="keypoints"), r"choose one of \('flatten', 'spatial-softmax'\)"),
        (dict(aug_rotate_deg=60.0), r"aug_rotate_deg must be in \[0, 45\]"),
        (dict(aug_zoom=-0.1), r"aug_zoom must be in \[0, 0.5\]"),
        (dict(augment=False, aug_zoom=0.1), "apply only with augment=True"),
        (dict(aug_tilt_deg=45.0), r"aug_tilt_deg must be in \[0, 30\]"),
        (dict(augment=False, aug_tilt_deg=5.0), "apply only with augment=True"),
    ],
)
def test_bad_config_values_raise(kw: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        AgentConfig(**kw)


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(actor="recurrent", critic="state"), "needs images"),
        (dict(actor="frame-stack", critic="state"), "needs images"),
        (dict(actor="state", critic="history-state"), "needs images"),
        (dict(actor="state", critic="history"), "needs images"),
    ],
)
def test_image_kinds_need_an_image_spec(kw: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make_agent(spec=STATE_SPEC, **kw)


def test_load_state_dict_rejects_mismatched_config() -> None:
    a = make_agent(tau=0.01)
    b = make_agent(tau=0.02)
    with pytest.raises(ValueError, match=r"\['tau'\]"):
        b.load_state_dict(a.state_dict())
    b.load_state_dict(a.state_dict(), strict_config=False)
    old = a.state_dict()  # a checkpoint written before a config field existed loads with its default
    old["config"] = {k: v for k, v in old["config"].items() if k != "encoder_precision"}
    make_agent(tau=0.01).load_state_dict(old)
    with pytest.raises(ValueError, match=r"\['encoder_precision'\]"):
        make_agent(tau=0.01, encoder_precision="bfloat16").load_state_dict(old)
    with pytest.raises(ValueError, match="obs_spec"):
        make_agent(spec=ObsSpec((H, H, 3), 10, 10)).load_state_dict(a.state_dict())


# --------------------------------------------------------------------- behaviour cloning (Nair et al. 2018)


def test_bc_loss_clones_the_demonstrated_actions() -> None:
    agent = make_agent(actor="recurrent", critic="state", bc_weight=50.0, bc_q_filter=False, aux_weight=0.0)
    batch = make_batch(demo=[True, True, False])
    first = agent.update(batch, update_actor=True)["losses/bc"]
    for _ in range(60):
        last = agent.update(batch, update_actor=True)["losses/bc"]
    assert last < 0.2 * first  # the actor moved onto the demonstrated actions
    assert "losses/bc" not in agent.update(make_batch(), update_actor=True)  # no demo step, no BC term
    assert "losses/bc" not in make_agent(bc_weight=0.0).update(batch, update_actor=True)


def _q_of_action_hook(sign: float):
    """Critic output replaced by sign * ||a||^2 (kept attached to the parameters)."""
    return lambda m, args, out: out * 0.0 + sign * args[3].pow(2).sum(-1, keepdim=True)


@pytest.mark.parametrize("sign,expect_pass", [(-1.0, False), (1.0, True)])
def test_q_filter_clones_only_where_the_critic_prefers_the_demo(sign: float, expect_pass: bool) -> None:
    agent = make_agent(actor="recurrent", critic="state", bc_weight=1.0, bc_q_filter=True)
    batch = make_batch(b=4, demo=[True, True, True, False])
    batch.action[:] = np.sign(batch.action) * 0.95  # demonstrated actions far from the initial actor's
    agent.critic.register_forward_hook(_q_of_action_hook(sign))
    m = agent.update(batch, update_actor=True)
    # Q = -||a||^2 prefers the actor's small actions (nothing cloned); Q = +||a||^2 prefers the demos.
    assert m["bc/q_filter_pass"] == (1.0 if expect_pass else 0.0)
    assert (m["losses/bc"] > 0) == expect_pass


def test_q_filter_never_adds_bc_loss() -> None:
    batch = make_batch(demo=[True, False, True])
    on = make_agent(seed=3, bc_weight=1.0, bc_q_filter=True).update(batch, update_actor=True)
    off = make_agent(seed=3, bc_weight=1.0, bc_q_filter=False).update(batch, update_actor=True)
    assert 0.0 <= on["bc/q_filter_pass"] <= 1.0 and "bc/q_filter_pass" not in off
    assert on["losses/bc"] <= off["losses/bc"] + 1e-7


# ----------------------------------------------------------------------------- policy / learner split


@pytest.mark.parametrize("kw,spec", [(dict(actor="recurrent", critic="history-state"), SPEC),
                                     (dict(actor="frame-stack", critic="history"), SPEC),
                                     (dict(actor="state", critic="state"), STATE_SPEC)])
def test_policy_is_built_and_acts_without_any_critic(kw: dict[str, Any], spec: ObsSpec) -> None:
    cfg = AgentConfig(**{**SMALL, **kw})
    policy = ActorPolicy(cfg, spec, CPU, torch.Generator().manual_seed(0))
    parts = [v for v in vars(policy).values() if isinstance(v, nn.Module)]
    assert {id(m) for m in parts} == {id(policy.actor), id(policy.actor_target), id(policy.normalizers)}
    assert not any(isinstance(m, (Critic, HistoryEncoder)) for part in parts for m in part.modules())
    assert not any(isinstance(v, (torch.optim.Optimizer, Learner)) for v in vars(policy).values())
    agent = make_agent(seed=0, spec=spec, **kw)  # the learner initialises its networks after the actor
    assert isinstance(agent.policy, ActorPolicy) and isinstance(agent.learner, Learner)
    assert agent.learner.policy is agent.policy and agent.actor is agent.policy.actor
    assert same(params(policy.actor), params(agent.actor)) and same(params(policy.actor_target), params(agent.actor))
    assert policy.num_parameters() == agent.num_parameters()["actor"]
    batch = make_batch(image=spec.image_shape is not None)
    agent.update_normalizers(batch.obs)
    agent.update(batch, update_actor=True)
    policy.load_state_dict(agent.state_dict())  # a student loads the RL actor from an agent checkpoint
    assert set(policy.state_dict()) == {"actor", "actor_target", "normalizers"}
    hidden_p, hidden_a = policy.initial_hidden(3), agent.initial_hidden(3)
    for t in range(3):
        first = batch.is_first[:, t] | (t == 0)
        a_p, hidden_p = policy.act(step_obs(batch, t), hidden_p, first, explore=False)
        a_a, hidden_a = agent.act(step_obs(batch, t), hidden_a, first, explore=False)
        np.testing.assert_array_equal(a_p, a_a)


class _KeySpy(dict):
    """An observation dict that records which keys were read."""

    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self.read: set[str] = set()

    def __getitem__(self, key: str) -> Any:
        self.read.add(key)
        return super().__getitem__(key)

    def get(self, key: str, default: Any = None) -> Any:
        self.read.add(key)
        return super().get(key, default)


@pytest.mark.parametrize("actor", ["recurrent", "frame-stack", "recurrent-percept"])
def test_policy_act_reads_only_the_actor_view(actor: str) -> None:
    spec = PERCEPT_SPEC if actor == "recurrent-percept" else SPEC
    agent = make_agent(actor=actor, critic="history-state", spec=spec)
    batch = make_batch(image=spec.image_shape is not None, percept_dim=spec.percept_dim)
    agent.update_normalizers(batch.obs)
    policy = agent.policy

    def rollout(poison: bool, explore: bool) -> tuple[list[np.ndarray], set[str]]:
        policy.generator.manual_seed(4)
        hidden, out, read = policy.initial_hidden(3), [], set()
        for t in range(3):
            full = step_obs(batch, t)
            if poison:  # privileged keys present but NaN, and the other kind of actor's view key as garbage
                full = {k: np.full_like(v, np.nan) if k in ("state", "achieved_goal") else v for k, v in full.items()}
                if actor == "recurrent-percept":  # it never looks at a camera image
                    full["image"] = np.full((3, 84, 84, 3), 255, np.uint8)
                else:  # an image actor (what is exported) never reads a perfect-perception percept
                    full["percept"] = np.full((3, 3), np.nan, np.float32)
            obs = _KeySpy({k: v for k, v in full.items() if poison or k in ACTOR_KEYS})
            a, hidden = policy.act(obs, hidden, np.array([t == 0] * 3), explore=explore)
            out.append(a)
            read |= obs.read
        return out, read

    for explore in (False, True):
        clean, read_clean = rollout(False, explore)
        poisoned, read_poisoned = rollout(True, explore)
        np.testing.assert_array_equal(np.stack(clean), np.stack(poisoned))
        assert read_clean <= set(ACTOR_KEYS) and read_poisoned <= set(ACTOR_KEYS)


def test_unroll_windows_split_burn_in_from_training_frames() -> None:
    assert list(windows(5, 2, True)) == [(0, 2, False), (2, 5, True)]
    assert list(windows(5, 0, True)) == [(0, 5, True)]
    assert list(windows(6, 6, True)) == [(0, 6, False)]  # targets: everything without gradient
    assert list(windows(4, 2, False)) == [(0, 2, False), (2, 4, False)]


def test_td_target_and_smoothing_by_hand() -> None:
    reward = torch.tensor([[-1.0, 0.0, -1.0]])
    next_q = torch.tensor([[[-2.0, -4.0], [5.0, 3.0], [-60.0, -55.0]]])  # (B=1, S=3, num_q=2)
    # y = r + 0.9 * min_j Q_j = [-4.6, 2.7, -55], clipped to [-1/(1-0.9), 0] = [-10, 0]
    torch.testing.assert_close(losses.td_target(reward, next_q, 0.9, clip=True), torch.tensor([[-4.6, 0.0, -10.0]]))
    torch.testing.assert_close(losses.td_target(reward, next_q, 0.9, clip=False), torch.tensor([[-4.6, 2.7, -55.0]]))
    # a' = clip(a + clip(0.2 * eps, -0.5, 0.5), -1, 1)
    action, eps = torch.tensor([0.9, -0.2, 0.0]), torch.tensor([1.0, -3.0, 0.5])
    torch.testing.assert_close(losses.smoothed_target_action(action, eps, 0.2, 0.5), torch.tensor([1.0, -0.7, 0.1]))


def test_masks_and_losses_by_hand() -> None:
    train = torch.tensor([[False, True, True, True]])
    valid = torch.tensor([[True, True, True, True, False]])
    is_first = torch.tensor([[False, False, True, False, False]])
    # step 1 ends at an episode start, step 3 at an invalid frame, step 0 is outside the window
    assert torch.equal(losses.training_mask(train, valid, is_first), torch.tensor([[0.0, 0.0, 1.0, 0.0]]))

    q = torch.tensor([[[1.0, 2.0], [0.0, 0.0], [3.0, 5.0]]])  # (1, 3, 2)
    target = torch.tensor([[0.0, 10.0, 1.0]])
    mask, count = torch.tensor([[1.0, 0.0, 1.0]]), torch.tensor(2.0)
    # head 1: (1^2 + 2^2) / 2 = 2.5; head 2: (2^2 + 4^2) / 2 = 10; the masked step (error 10) does not count
    assert losses.critic_loss(q, target, mask, count).item() == pytest.approx(12.5)
    assert losses.critic_loss(q[..., :1], target, mask, count).item() == pytest.approx(2.5)

    q_pi, pi = torch.tensor([[1.0, 3.0]]), torch.tensor([[[0.5, 0.5], [1.0, 0.0]]])
    # -(1 + 3) / 2 + 1.0 * (0.25 + 0.5) / 2
    assert losses.actor_loss(q_pi, pi, torch.ones(1, 2), torch.tensor(2.0), 1.0).item() == pytest.approx(-1.625)
    pred, goal = torch.tensor([[[1.0, 0.0, 0.0], [4.0, 4.0, 4.0]]]), torch.zeros(1, 2, 3)
    assert losses.aux_loss(pred, goal, torch.tensor([[1.0, 0.0]])).item() == pytest.approx(1.0 / 3.0)

    demo_mask = torch.tensor([[1.0, 1.0, 0.0]])
    q_demo, q_actor = torch.tensor([[1.0, -1.0, 5.0]]), torch.zeros(1, 3)
    # clone where the critic prefers the demonstration, and only on demonstration steps
    assert torch.equal(losses.q_filter(demo_mask, q_demo, q_actor), torch.tensor([[1.0, 0.0, 0.0]]))
    pi, demo_action = torch.tensor([[[0.0, 0.0], [1.0, 1.0]]]), torch.tensor([[[1.0, 1.0], [1.0, -1.0]]])
    # per-step errors mean_a: 1 and 2; the Q-filter drops steps but keeps the denominator (demo steps)
    assert losses.bc_loss(pi, demo_action, torch.ones(1, 2), torch.tensor(2.0)).item() == pytest.approx(1.5)
    assert losses.bc_loss(pi, demo_action, torch.tensor([[0.0, 1.0]]), torch.tensor(2.0)).item() == pytest.approx(1.0)
    with pytest.raises(NonFiniteLossError, match="losses/critic"):
        losses.check_finite("losses/critic", torch.tensor(float("nan")))


def test_the_tilt_is_refused_for_a_camera_whose_field_of_view_it_does_not_model() -> None:
    from robo_asym.config import TrainConfig
    from robo_asym.distill.config import DistillConfig
    from robo_asym.envs.config import EnvConfig

    tilt = AgentConfig(aug_tilt_deg=5.0)
    TrainConfig(env=EnvConfig(camera="front"), agent=tilt)  # the front camera at its own 45 degrees
    TrainConfig(env=EnvConfig(camera="side"), agent=AgentConfig(aug_rotate_deg=5.0))  # no tilt: any camera
    for env in (EnvConfig(camera="side"), EnvConfig(camera_fovy=30.0)):
        for make in (lambda e: TrainConfig(env=e, agent=tilt), lambda e: DistillConfig(env=e, agent=tilt)):
            with pytest.raises(ValueError, match=r"aug_tilt_deg assumes the front camera's 45-degree field of view"):
                make(env)


def test_aux_error_cm_is_the_denormalised_head_error_in_centimetres() -> None:
    from robo_asym.algorithms.learner import aux_error_cm
    from robo_asym.networks import RunningNormalizer

    norm = RunningNormalizer(3)
    norm.update(np.array([[1.0, 0.0, 0.4], [1.4, 0.2, 0.4]]))  # mean (1.2, 0.1, 0.4), std (0.2, 0.1, eps)
    goal = torch.tensor([[[1.3, 0.05, 0.4], [1.1, 0.1, 0.4]]])  # (B=1, S=2, 3)
    exact = norm(goal)
    mask, count = torch.ones(1, 2), torch.tensor(2.0)
    assert float(aux_error_cm(exact, goal, norm, mask, count)) == pytest.approx(0.0, abs=1e-4)
    off = exact + torch.tensor([1.0, 0.0, 0.0])  # one std (0.2 m) off in x
    assert float(aux_error_cm(off, goal, norm, mask, count)) == pytest.approx(20.0, rel=1e-4)
    # masked steps do not count: only the first step, 20 cm off, over a count of 1
    assert float(aux_error_cm(off, goal, norm, torch.tensor([[1.0, 0.0]]), torch.tensor(1.0))) == pytest.approx(20.0)


# ----------------------------------------------------------------------------- percept actors


@pytest.mark.parametrize("critic", ["history-state", "history"])
def test_a_percept_agents_history_critic_reads_percept_and_owns_no_cnn(critic: str) -> None:
    """Beside a percept actor, c_t summarises percept (where a pixel agent's CNN features would be): the
    critic's values move with obs['percept'] and nothing in the agent is a convolution."""
    agent = make_agent(actor="recurrent-percept", critic=critic, spec=PERCEPT_SPEC)
    assert not any(isinstance(m, nn.Conv2d) for net in (agent.actor, agent.critic) for m in net.modules())
    assert agent.critic.history is not None and not agent.critic.history.owns_encoder
    batch = make_batch(image=False, percept_dim=6)
    agent.update_normalizers(batch.obs)
    learner = agent.learner

    def q(b: FakeHerBatch) -> torch.Tensor:
        prep = learner.prepare_batch(b)
        with torch.no_grad():
            return agent.critic(*learner.critic_inputs(prep.seq, True, None, prep.steps, 0), prep.batch.action)

    moved = make_batch(image=False, percept_dim=6)
    moved.obs["percept"][:, 1:] += 1.0
    assert not torch.allclose(q(batch)[:, 1:], q(moved)[:, 1:])
    torch.testing.assert_close(q(batch)[:, :1], q(moved)[:, :1])  # c_0 has seen only percept_0 (unchanged)


def test_a_percept_actor_is_refused_without_percept_and_for_export() -> None:
    with pytest.raises(ValueError, match="obs_mode='percept'"):
        make_agent(actor="recurrent-percept", spec=STATE_SPEC)
    agent = make_agent(actor="recurrent-percept", spec=PERCEPT_SPEC)
    with pytest.raises(ValueError, match="no real robot has"):
        agent.policy.actor_for_export()
    obs = step_obs(make_batch(image=False), 0)  # a state env's observation: no percept
    with pytest.raises(ValueError, match="obs_mode='percept'"):
        agent.act(obs, agent.initial_hidden(3), np.ones(3, bool), explore=False)


def test_a_percept_actor_derives_the_percept_world_and_is_refused_on_reach() -> None:
    from robo_asym.config import TrainConfig
    from robo_asym.envs import EnvConfig

    percept = AgentConfig(actor="recurrent-percept", critic="history")
    cfg = TrainConfig(env=EnvConfig(task="peek_push"), agent=percept)
    assert cfg.obs_mode == cfg.env.obs_mode == "percept" and not percept.reads_images
    assert TrainConfig(env=EnvConfig(task="push"), agent=AgentConfig(critic="history")).obs_mode == "pixels"
    with pytest.raises(ValueError, match="actor 'recurrent-percept' reads the block's percept, and task 'reach'"):
        TrainConfig(env=EnvConfig(task="reach"), agent=percept)
    with pytest.raises(ValueError, match="beside a percept actor reads percept"):
        AgentConfig(actor="recurrent-percept", critic="history", random_conv=0.5, strong_aug_mode="svea")


def test_flickered_percept_steps_stay_out_of_the_percept_statistics() -> None:
    # a flickered step's percept is all zeros: counting it would pull the mean to 0 and inflate the spread
    agent = make_agent(actor="recurrent-percept", spec=PERCEPT_SPEC)
    rng = np.random.default_rng(0)
    seen = rng.normal(1.0, 0.1, size=(2, 30, 6)).astype(np.float32)
    flickered = seen.copy()
    flickered[:, ::2] = 0.0
    agent.policy.update_normalizers({"percept": flickered})
    norm = agent.policy.percept_norm
    kept = seen[:, 1::2].reshape(-1, 6)
    assert int(norm.count.item()) == len(kept)
    np.testing.assert_allclose(norm.mean.numpy(), kept.mean(axis=0), rtol=1e-5)
    agent.policy.update_normalizers({"percept": np.zeros((5, 6), np.float32)})  # all blank: nothing to add
    assert int(norm.count.item()) == len(kept)
