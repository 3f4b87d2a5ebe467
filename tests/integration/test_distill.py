"""`robo-asym distill`: DAgger labels, the student's inputs, the run directory, learning, bad input."""

import copy
import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch
from eval_scripts import load_eval_script

import robo_asym
from robo_asym.algorithms.config import AgentConfig
from robo_asym.algorithms.policy import ActorPolicy
from robo_asym.algorithms.td3 import AsymmetricAgent
from robo_asym.cli import main as cli_main
from robo_asym.config import TrainConfig
from robo_asym.deploy import Policy
from robo_asym.deploy.export import load_agent
from robo_asym.distill import DistillConfig, Distiller, LabelledReplay, load_teacher, student_loss
from robo_asym.distill import dagger as dagger_mod
from robo_asym.distill.cli import preset_base
from robo_asym.distill.config import DISTILL_AUX_WEIGHT
from robo_asym.distill.data import episode_error
from robo_asym.envs.config import EnvConfig
from robo_asym.evaluation import ExpertPolicy
from robo_asym.evaluation.cli import eval_main
from robo_asym.specs import ACHIEVED_GOAL, STATE, obs_spec_for
from robo_asym.train.checkpoint import save_checkpoint
from robo_asym.train.loop import read_metrics

ITERATIONS = 6
UPDATES = 160


def tiny(**changes) -> DistillConfig:
    """The debug preset's world and student (32 px reach), with a few-second DAgger schedule."""
    base = preset_base("debug")
    fields = dict(iterations=1, episodes_per_iteration=1, updates_per_iteration=0, batch_size=16, seq_len=8,
                  eval_episodes=5, eval_splits=("train",), eval_every=0)
    return dataclasses.replace(base, **{**fields, **changes})


@pytest.fixture(scope="module")
def distilled(tmp_path_factory):
    d = tmp_path_factory.mktemp("distill") / "reach"
    # one thread: the CI-sized budget, and no oversubscription on a busy machine; 10 evaluation episodes, so
    # that the issue's >= 0.9 is 9 of 10 (it scored 10 of 10 on the EPYC; an untrained student scores 0)
    cfg = tiny(iterations=ITERATIONS, episodes_per_iteration=4, updates_per_iteration=UPDATES, eval_every=2,
               torch_threads=1, eval_episodes=10)
    threads = torch.get_num_threads()
    try:
        summary = Distiller(cfg, d, progress=False).run()
    finally:
        torch.set_num_threads(threads)
    return d, summary


class SpyTeacher:
    """The scripted expert, remembering every observation it was shown and every label it gave."""

    def __init__(self, task: str) -> None:
        self.expert = ExpertPolicy(task)
        self.seen: list[dict[str, np.ndarray]] = []
        self.labels: list[np.ndarray] = []
        self.ran: list[np.ndarray] = []

    def reset(self, batch_size: int) -> None:
        self.expert.reset(batch_size)

    def act(self, obs, first):
        action = self.expert.act(obs, first)
        self.seen.append({k: np.array(v) for k, v in obs.items()})
        self.labels.append(np.array(action))
        return action

    def executed(self, actions):
        self.expert.executed(actions)
        self.ran.append(np.array(actions))


def _episodes_of(d: Distiller, n: int) -> list[dict]:
    return [d.data.episode(i) for i in range(n)]


def test_labels_are_the_teachers_actions_at_the_states_the_mixture_visited(tmp_path):
    spy = SpyTeacher("reach")
    d = Distiller(tiny(iterations=2), tmp_path / "run", teacher=spy, progress=False)
    at_rollout = copy.deepcopy(d.policy.normalizers.state_dict())  # the student's statistics while it drives
    try:
        d.collect(beta=0.0)  # the student drives; the teacher labels every step
        d.collect(beta=1.0)  # the teacher drives
    finally:
        d.close()
    student_ep, teacher_ep = _episodes_of(d, 2)
    steps = student_ep["action"].shape[0]
    assert steps == 50 and len(spy.labels) == 2 * steps
    for ep, calls in ((student_ep, range(0, steps)), (teacher_ep, range(steps, 2 * steps))):
        for t, call in enumerate(calls):
            for key, value in ep["obs"].items():  # the teacher saw exactly the stored (visited) frame
                np.testing.assert_array_equal(spy.seen[call][key][0], value[t])
            np.testing.assert_allclose(ep["labels"][t], spy.labels[call][0])
        assert STATE in spy.seen[calls[0]]  # the teacher's right: the privileged state
    # stored actions are the executed ones: the student's own in its episode, the teacher's in the other
    np.testing.assert_array_equal(teacher_ep["action"], teacher_ep["labels"])
    # ... and the teacher is told what ran at every step (its memory follows the student's actions)
    np.testing.assert_array_equal(np.concatenate(spy.ran)[:steps], student_ep["action"])
    assert np.abs(student_ep["action"] - student_ep["labels"]).max() > 0.1  # an untrained student
    assert d.policy.state_norm.count.item() == 0  # no privileged key reaches the student, not even its statistics
    assert d.policy.proprio_norm.count.item() == 2 * (steps + 1)
    policy, hidden = d.policy, d.policy.initial_hidden(1)
    policy.normalizers.load_state_dict(at_rollout)
    for t in range(steps):  # ... and they are what the student outputs given the executed history
        obs = {k: np.array(v[t][None]) for k, v in student_ep["obs"].items()}
        a, hidden = policy.act(obs, hidden, np.array([t == 0]), explore=False)
        np.testing.assert_allclose(a[0], student_ep["action"][t], rtol=1e-5, atol=1e-6)
    # the held-out error unrolls a stored episode as the student drove it: its actions against the labels
    want = float(((student_ep["action"] - student_ep["labels"]) ** 2).mean())
    assert episode_error(policy, d.data, [0]) == pytest.approx(want, rel=1e-4)


def _synthetic_replay(spec, episodes: int = 3) -> LabelledReplay:
    rng = np.random.default_rng(0)
    data = LabelledReplay(spec, episodes, 50)
    for _ in range(episodes):
        obs = {k: (rng.integers(0, 255, (51, *shape)) if dtype == np.uint8 else rng.normal(size=(51, *shape)))
               .astype(dtype) for k, (shape, dtype) in spec.shapes().items()}
        data.add({"obs": obs, "action": rng.uniform(-1, 1, (50, 4)).astype(np.float32)},
                 rng.uniform(-1, 1, (50, 4)).astype(np.float32))
    return data


@pytest.mark.parametrize("aug", [{}, {"random_conv": 0.5, "strong_aug_mode": "svea"},
                                 {"aug_rotate_deg": 8.0, "aug_zoom": 0.1, "aug_tilt_deg": 6.0}])
def test_the_student_never_receives_privileged_state(aug):
    spec = obs_spec_for(False, 32)
    cfg = dataclasses.replace(preset_base("debug").agent, **aug)
    policy = ActorPolicy(cfg, spec, torch.device("cpu"), torch.Generator().manual_seed(0))
    data = _synthetic_replay(spec)
    sample, labels = data.sample(4, 8, np.random.default_rng(1), burn_in=2)
    poisoned = sample._replace(obs={**sample.obs, STATE: np.full_like(sample.obs[STATE], np.nan),
                                    ACHIEVED_GOAL: np.full_like(sample.obs[ACHIEVED_GOAL], np.nan)})
    seen_keys = []
    inputs = policy.sequence_inputs
    policy.sequence_inputs = lambda obs, *a: seen_keys.append(set(obs)) or inputs(obs, *a)  # spy
    state = policy.generator.get_state()
    clean_loss = student_loss(policy, sample, labels)
    policy.generator.set_state(state)
    poisoned_loss = student_loss(policy, poisoned, labels)
    assert torch.isfinite(clean_loss) and clean_loss.item() == poisoned_loss.item()
    assert seen_keys and all(keys <= {"image", "proprio", "desired_goal"} for keys in seen_keys)
    clean_loss.backward()
    assert all(p.grad is None or torch.isfinite(p.grad).all() for p in policy.actor.parameters())
    # the labels matter: the loss is the regression to them over the trained steps only
    assert student_loss(policy, sample, labels + 0.5).item() != pytest.approx(clean_loss.item())
    burned = labels.copy()
    burned[:, :2] = 9.0  # burn-in steps carry no loss
    policy.generator.set_state(state)
    assert student_loss(policy, sample, burned).item() == pytest.approx(clean_loss.item())
    obs = {k: v[:, 0] for k, v in sample.obs.items()}
    a, _ = policy.act(obs, policy.initial_hidden(4), np.ones(4, bool), explore=False)
    b, _ = policy.act({k: v[:, 0] for k, v in poisoned.obs.items()}, policy.initial_hidden(4), np.ones(4, bool),
                      explore=False)
    np.testing.assert_array_equal(a, b)


def test_the_student_trains_on_the_learners_augmentation_and_acts_on_raw_frames():
    """With rotation, zoom, tilt and the colour jitter on, the student's CNN reads exactly weak_augment(frames) of the
    learner."""
    from robo_asym.algorithms.learner import weak_augment

    spec = obs_spec_for(False, 32)
    cfg = dataclasses.replace(preset_base("debug").agent, aug_rotate_deg=8.0, aug_zoom=0.1, aug_tilt_deg=6.0,
                              aug_colour_jitter=0.3)
    policy = ActorPolicy(cfg, spec, torch.device("cpu"), torch.Generator().manual_seed(0))
    sample, labels = _synthetic_replay(spec).sample(4, 8, np.random.default_rng(1), burn_in=2)
    seen = []
    policy.actor.encoder.register_forward_hook(lambda m, args, out: seen.append(args[0].clone()))
    g = torch.Generator()
    g.set_state(policy.generator.get_state())
    student_loss(policy, sample, labels)
    frames = torch.from_numpy(np.asarray(sample.obs["image"])[:, : labels.shape[1]])
    want = weak_augment(frames, cfg, g)
    assert not torch.equal(want, frames)
    assert torch.equal(torch.cat(seen, dim=1).reshape(want.shape), want)


def test_the_auxiliary_loss_reads_the_block_position_as_a_target_only():
    spec = obs_spec_for(False, 32)
    cfg = preset_base("debug").agent
    agent = AsymmetricAgent(cfg, spec, torch.device("cpu"), torch.Generator().manual_seed(0))
    policy, head = agent.policy, agent.learner.aux_head
    assert head is not None and cfg.aux_weight == DISTILL_AUX_WEIGHT
    sample, labels = _synthetic_replay(spec).sample(4, 8, np.random.default_rng(1), burn_in=2)
    moved = sample._replace(obs={**sample.obs, ACHIEVED_GOAL: sample.obs[ACHIEVED_GOAL] + 0.3})
    state = policy.generator.get_state()

    def loss(s, weight, terms=None):
        policy.generator.set_state(state)
        return student_loss(policy, s, labels, head, weight, terms)

    terms = {}
    total = loss(sample, 1.0, terms)
    assert set(terms) == {"losses/distill", "losses/aux", "aux/block_error_cm"}
    assert terms["aux/block_error_cm"] > 0
    assert total.item() == pytest.approx(terms["losses/distill"] + terms["losses/aux"], rel=1e-5)
    assert loss(sample, 0.0).item() == pytest.approx(terms["losses/distill"])  # off: the action regression alone
    assert loss(moved, 1.0).item() != pytest.approx(total.item())  # the block position is the target...
    seen = []
    inputs = policy.sequence_inputs
    policy.sequence_inputs = lambda obs, *a: seen.append(set(obs)) or inputs(obs, *a)
    loss(moved, 1.0)
    assert seen and all(keys <= {"image", "proprio", "desired_goal"} for keys in seen)  # ...never an input
    policy.sequence_inputs = inputs
    loss(sample, 1.0).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in head.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in policy.actor.encoder.parameters())


def test_on_a_task_with_an_object_the_auxiliary_target_is_the_state_block_not_the_goal_frame():
    spec = obs_spec_for(True, 32, peek=True)  # peek_push: achieved_goal = block minus the hidden pad's offset
    agent = AsymmetricAgent(preset_base("debug").agent, spec, torch.device("cpu"), torch.Generator().manual_seed(0))
    policy, head = agent.policy, agent.learner.aux_head
    sample, labels = _synthetic_replay(spec).sample(4, 8, np.random.default_rng(1), burn_in=2)
    state = policy.generator.get_state()

    def loss(s):
        policy.generator.set_state(state)
        return student_loss(policy, s, labels, head, 1.0).item()

    base = loss(sample)
    shifted = sample.obs[ACHIEVED_GOAL] + np.float32(0.075)
    assert loss(sample._replace(obs={**sample.obs, ACHIEVED_GOAL: shifted})) == pytest.approx(base)
    block = sample.obs[STATE].copy()
    block[..., 3:6] += 0.3  # the state's object_pos
    assert loss(sample._replace(obs={**sample.obs, STATE: block})) != pytest.approx(base)


def test_labels_follow_the_sampled_windows():
    spec = obs_spec_for(False, 8)
    data = _synthetic_replay(spec)
    sample, labels = data.sample(6, 5, np.random.default_rng(3), burn_in=4)
    for i in range(6):
        ep = data.episode(int(sample.episode_index[i]))
        for j in range(9):
            step = int(sample.start[i]) - 4 + j
            want = ep["labels"][step] if step >= 0 else np.zeros(4)
            np.testing.assert_array_equal(labels[i, j], want)
            if step >= 0:
                np.testing.assert_array_equal(sample.action[i, j], ep["action"][step])


def test_a_short_distillation_learns_reach_from_pixels(distilled):
    run_dir, summary = distilled
    assert summary["eval/train/success_rate"] >= 0.9  # 9 of 10 episodes (an untrained student: 0)
    rows = read_metrics(run_dir)
    assert [r["iteration"] for r in rows] == list(range(1, ITERATIONS + 1))
    assert [r["distill/beta"] for r in rows] == [0.5**i for i in range(ITERATIONS)]
    assert rows[0]["distill/teacher_episodes"] == 4  # beta_0 = 1: iteration 0 is the teacher's alone
    # each iteration after the first logs the student's error on its new episodes before it trains on them
    assert ["losses/distill_new_episodes" in r for r in rows] == [False] + [True] * (ITERATIONS - 1)
    # the student's auxiliary block-position loss (agent.aux_weight 0.1) is logged and its head trains
    assert all(np.isfinite(r["losses/aux"]) and r["losses/aux"] > 0 for r in rows)
    assert [("eval/train/success_rate" in r) for r in rows] == [False, True] * 3  # every 2nd iteration
    assert rows[-1]["updates"] == ITERATIONS * UPDATES and rows[-1]["env_steps"] == ITERATIONS * 4 * 50
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["distill"]["beta_decay"] == 0.5 and cfg["teacher"] == "expert"
    heads = []
    for name in ("fresh-a", "fresh-b"):  # the same seed's untrained student, twice: one initial head
        fresh = Distiller(DistillConfig.from_dict(cfg["distill"]), run_dir.parent / name, progress=False)
        fresh.close()
        heads.append(fresh.aux_head.state_dict())
    trained = torch.load(run_dir / "checkpoints" / "final.pt", weights_only=False)["agent"]["aux_head"]
    assert all(torch.equal(v, heads[1][k]) for k, v in heads[0].items())
    assert any(not torch.equal(v, trained[k]) for k, v in heads[0].items())  # trained: it is in the optimiser


def test_a_distilled_run_evaluates_and_exports_like_a_trained_one(distilled, tmp_path):
    run_dir, summary = distilled
    assert {p.name for p in (run_dir / "checkpoints").iterdir()} == {"latest.pt", "final.pt",
                                                                     f"aggregate-{ITERATIONS:04d}.npz"}
    agent, cfg, _ = load_agent(run_dir)
    assert cfg.agent.actor == "recurrent" and cfg.task == "reach"
    assert eval_main([str(run_dir), "--splits", "train", "--episodes", "2", "--out", str(tmp_path / "ev")]) == 0
    report = json.loads((tmp_path / "ev" / "eval.json").read_text())
    assert report["runs"][run_dir.name]["splits"]["train"]["success_rate"] >= 0.5
    assert cli_main(["export", str(run_dir), "--out", str(tmp_path / "policy.pt")]) == 0
    policy = Policy.load(tmp_path / "policy.pt")
    env = robo_asym.make(cfg.env)
    obs, _ = env.reset(seed=7)
    hidden, first = agent.initial_hidden(1), np.ones(1, dtype=bool)
    for _ in range(6):
        a_ref, hidden = agent.act({k: v[None] for k, v in obs.items()}, hidden, first, explore=False)
        a = policy.act(obs["image"], obs["proprio"], obs["desired_goal"])
        np.testing.assert_allclose(a, a_ref[0], rtol=1e-5, atol=1e-5)
        obs, *_ = env.step(a)
        first[:] = False
    env.close()


def _state_teacher_run(tmp_path, task: str):
    """A (untrained) state-actor run checkpoint for ``task``, in the training checkpoint format."""
    cfg = TrainConfig(env=EnvConfig(task=task, obs_mode="state"),
                      agent=AgentConfig(actor="state", critic="state"))
    spec = obs_spec_for(task != "reach", None)
    agent = AsymmetricAgent(cfg.agent, spec, torch.device("cpu"), torch.Generator().manual_seed(0))
    run = tmp_path / f"teacher-{task}"
    save_checkpoint(run / "checkpoints" / "final.pt", {"config": cfg.to_dict(), "obs_spec": spec.to_dict(),
                                                       "agent": agent.state_dict(), "task": task})
    return run


@pytest.mark.parametrize("changes, match", [
    ({"beta0": 1.5}, "beta0"), ({"beta0": -0.1}, "beta0"), ({"beta_decay": 1.2}, "beta_decay"),
    ({"beta_decay": -1.0}, "beta_decay"), ({"iterations": 0}, "iterations"),
    ({"episodes_per_iteration": 0}, "episodes_per_iteration"), ({"updates_per_iteration": -1}, "updates"),
    ({"seq_len": 40, "burn_in": 20}, "50-step"), ({"lr": 0.0}, "lr"), ({"eval_splits": ("nope",)}, "nope"),
    ({"strength_ramp": -1}, "strength_ramp"), ({"strength_ramp": 1.5}, "strength_ramp"),
    ({"iterations": 3, "strength_ramp": 3}, "strength_ramp must be <= iterations - 1 = 2"),
])
def test_bad_settings_are_refused(changes, match, no_env):
    with pytest.raises(ValueError, match=match):
        tiny(**changes)


def test_bad_teachers_are_refused_before_any_env_work(distilled, tmp_path, no_env, capsys):
    cfg = tiny()
    with pytest.raises(ValueError, match="student must be a pixel actor"):
        dataclasses.replace(cfg, agent=AgentConfig(actor="state"))
    with pytest.raises(ValueError, match="state actor"):  # a recurrent (image) run cannot teach
        Distiller(cfg, tmp_path / "a", teacher=str(distilled[0]))
    with pytest.raises(ValueError, match="task 'push'"):
        Distiller(cfg, tmp_path / "b", teacher=str(_state_teacher_run(tmp_path, "push")))
    with pytest.raises(ValueError, match="does not exist"):
        Distiller(cfg, tmp_path / "c", teacher=str(tmp_path / "missing"))
    with pytest.raises(ValueError, match="no scripted expert"):
        load_teacher("expert", "stack")
    assert not any((tmp_path / n).exists() for n in "abc")
    argv = ["distill", "--teacher", "expert", "--preset", "debug", "--out", str(tmp_path / "d")]
    for extra, match in ((["--beta0", "2"], "beta0"), (["--resume", "x"], "takes only --teacher"),
                         (["--beta-decay", "3"], "--beta-decay must be in [0, 1]")):
        assert cli_main(argv + extra) == 2
        assert match in capsys.readouterr().err
    assert cli_main(["distill", "--out", str(tmp_path / "e")]) == 2
    assert "--teacher is required" in capsys.readouterr().err
    assert cli_main(["distill", "--resume", str(tmp_path / "none")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_a_state_actor_run_teaches(tmp_path):
    teacher = load_teacher(str(_state_teacher_run(tmp_path, "reach")), "reach")
    d = Distiller(tiny(), tmp_path / "run", teacher=teacher, progress=False)
    try:
        d.collect(beta=1.0)
    finally:
        d.close()
    ep = d.data.episode(0)
    teacher.reset(1)
    a = teacher.act({k: np.array(v[:1]) for k, v in ep["obs"].items()}, np.ones(1, bool))
    np.testing.assert_allclose(ep["labels"][0], a[0], rtol=1e-6)


class InterruptingTeacher(ExpertPolicy):
    """The scripted expert, until its ``stop_at``-th episode: there it is Ctrl-C."""

    def __init__(self, task: str, stop_at: int) -> None:
        super().__init__(task)
        self.resets, self.stop_at = 0, stop_at

    def reset(self, batch_size: int) -> None:
        self.resets += 1
        if self.resets == self.stop_at:
            raise KeyboardInterrupt
        super().reset(batch_size)


def test_resume_after_an_interrupt_is_exact(tmp_path):
    # with a strength curriculum (iteration 0 canonical, 1 full): the resumed pool must collect at iteration 1's
    cfg = tiny(iterations=2, updates_per_iteration=3, batch_size=4, seq_len=4, eval_episodes=1, strength_ramp=1)
    Distiller(cfg, tmp_path / "full", teacher=ExpertPolicy("reach"), progress=False).run()
    with pytest.raises(KeyboardInterrupt):  # in the second iteration's rollout: latest.pt is the first's
        Distiller(cfg, tmp_path / "cut", teacher=InterruptingTeacher("reach", stop_at=2), progress=False).run()
    assert sorted(p.name for p in (tmp_path / "cut" / "checkpoints").iterdir()) == ["aggregate-0001.npz", "latest.pt"]
    first_sitting = torch.load(tmp_path / "cut" / "checkpoints" / "latest.pt", weights_only=False)["distill"]["wall_s"]
    # a run checkpointed before the student had its auxiliary loss resumes without it, as it ran
    shutil.copytree(tmp_path / "cut", tmp_path / "old")
    old = torch.load(tmp_path / "old" / "checkpoints" / "latest.pt", weights_only=False)
    assert old["distill"].pop("aux") is True
    group = old["distill"]["student_opt"]["param_groups"][0]  # an old run's optimiser held the actor alone
    for gone in group["params"][-2:]:  # the head's weight and bias, the last parameters
        old["distill"]["student_opt"]["state"].pop(gone, None)
    group["params"] = group["params"][:-2]
    torch.save(old, tmp_path / "old" / "checkpoints" / "latest.pt")
    before = Distiller(None, tmp_path / "old", teacher=ExpertPolicy("reach"), resume=True, progress=False)
    assert before.aux_head is None and len(before.params) == len(list(before.policy.actor.parameters()))
    before.pool.close()
    resumed = Distiller(None, tmp_path / "cut", teacher=ExpertPolicy("reach"), resume=True, progress=False).run()
    assert 0 < first_sitting < resumed["wall_s"]  # the wall time adds up over sittings
    full, cut = (torch.load(tmp_path / n / "checkpoints" / "final.pt", weights_only=False) for n in ("full", "cut"))
    for key in ("actor", "actor_target", "normalizers", "aux_head"):
        for name, value in full["agent"][key].items():
            assert torch.equal(value, cut["agent"][key][name]), (key, name)
    assert full["evals"] == cut["evals"] and full["env_steps"] == cut["env_steps"] == 100

    def rows(name):
        return [{k: v for k, v in r.items() if k != "charts/elapsed_s"} for r in read_metrics(tmp_path / name)]

    assert rows("full") == rows("cut") and len(rows("cut")) == 2


@pytest.mark.parametrize("num_envs", [1, 2])
def test_the_strength_ramp_widens_the_worlds_over_iterations(tmp_path, monkeypatch, num_envs):
    """strength_ramp 2: iteration 0 collects in the canonical scene, 1 at half strength, 2 on the full split
    (in every env worker); the in-run evaluation is on the full split throughout."""
    seen, evaluated = [], []
    collect, evaluate_splits = Distiller.collect, dagger_mod.evaluate_splits

    def spy_collect(self, beta):
        out = collect(self, beta)
        pool = self.pool
        domains = [pool._env.unwrapped.domain] if pool._vec is None else pool._vec.get_attr("domain")
        assert len({tuple(sorted(d.strengths.items())) for d in domains}) == 1
        seen.append(dict(domains[0].strengths))
        return out

    def spy_evaluate(agent, train_cfg, perception=None):
        evaluated.append(train_cfg.env.strength)
        return evaluate_splits(agent, train_cfg, perception)

    monkeypatch.setattr(Distiller, "collect", spy_collect)
    monkeypatch.setattr(dagger_mod, "evaluate_splits", spy_evaluate)
    cfg = tiny(iterations=3, strength_ramp=2, eval_every=1, eval_episodes=1, num_envs=num_envs,
               episodes_per_iteration=num_envs)
    Distiller(cfg, tmp_path / "ramp", progress=False).run()
    full = cfg.env.strengths()
    assert [set(s.values()) for s in seen[:1]] == [{0.0}]
    assert seen[1] == {g: v / 2 for g, v in full.items()} and seen[2] == full and max(full.values()) == 1.0
    assert evaluated == [1.0, 1.0, 1.0]
    assert [r["distill/strength"] for r in read_metrics(tmp_path / "ramp")] == [0.0, 0.5, 1.0]


def test_a_distilled_run_ships_with_a_card_that_says_how_it_was_made(distilled, tmp_path):

    run_dir, summary = distilled
    ship = load_eval_script("ship_policy")
    card = ship.main([str(run_dir), "--name", "reach-student", "--episodes", "2", "--splits", "train",
                      "--out-dir", str(tmp_path)])
    assert card["route"] == "distillation" and card["teacher"] == "expert" and card["iterations"] == ITERATIONS
    assert card["updates"] == ITERATIONS * UPDATES  # the student's gradient steps
    assert card["train_wall_s"] == pytest.approx(summary["wall_s"], rel=0.5) and summary["wall_s"] > 0
    text = (tmp_path / "reach-student.md").read_text()
    assert f"distilled with DAgger from the expert teacher ({ITERATIONS} iterations" in text
    assert "asymmetric learner" not in text and "| wall time | not recorded |" not in text
    assert "acting from the front camera, proprioception" in text and "ramped" not in text
    # a curriculum and a lens are part of how it was made
    env = {**card["config"]["env"], "camera_fovy": 30.0}
    other = ship.card_markdown("x", {**card, "strength_ramp": 2, "config": {**card["config"], "env": env}},
                               card["results"], 2, 0)
    assert "randomisation strength ramped from 0 to full over the first 2 iterations; no critic" in other
    assert "acting from the front camera (30 degree field of view), proprioception" in other
    assert "| actor's start | seeded initialisation |" in text  # and a pretrained encoder is named
    started = ship.card_markdown("x", {**card, "config": {**card["config"], "init_encoder": "enc.pt"}},
                                 card["results"], 2, 0)
    assert "| actor's start | encoder from `enc.pt` (a perception probe's), the rest seeded |" in started
    tuned_cfg = {**card["config"], "init_actor": "s", "critic_warmup_updates": 9}
    tuned = ship.card_markdown("x", {**card, "config": tuned_cfg}, card["results"], 2, 0)
    assert "| actor's start | actor from `s`, its first 9 updates the critic's alone |" in tuned


def test_train_init_actor_starts_rl_from_the_student_and_refuses_what_does_not_fit(distilled, tmp_path, capsys):
    """`robo-asym train --init-actor RUN_DIR`: distill, then fine-tune with the asymmetric critic."""
    from robo_asym.config import load_preset
    from robo_asym.train.loop import Trainer

    run_dir, _ = distilled
    student, student_cfg, _ = load_agent(run_dir)
    base = dataclasses.replace(load_preset("debug"), total_steps=100, warmup_steps=50, torch_threads=1)
    cfg = dataclasses.replace(base, init_actor=str(run_dir))
    cold = Trainer(base, tmp_path / "cold", progress=False)
    cold_actor = cold.agent.actor.state_dict()
    cold._close()
    trainer = Trainer(cfg, tmp_path / "ft", progress=False)
    taken = student.policy.actor_weights(student_cfg.eval_weights).state_dict()
    assert any(not torch.equal(cold_actor[k], taken[k]) for k in taken)  # without it: the seeded init
    for net in (trainer.agent.actor, trainer.agent.actor_target):
        for key, value in net.state_dict().items():
            assert torch.equal(value, taken[key]), key
    for key, value in trainer.agent.policy.normalizers.state_dict().items():
        assert torch.equal(value, student.policy.normalizers.state_dict()[key]), key

    class NoRandomWarmup:  # the loaded actor collects the warm-up: not one uniform random action is drawn
        bit_generator = trainer.warmup_rng.bit_generator  # (checkpoints still save the generator's state)

        def uniform(self, *args, **kwargs):
            raise AssertionError("a warm-started run took uniform random warm-up actions")

    trainer.warmup_rng = NoRandomWarmup()
    trainer.run()
    assert json.loads((tmp_path / "ft" / "config.json").read_text())["config"]["init_actor"] == str(run_dir)
    assert trainer.agent.num_actor_updates > 0
    assert any(not torch.equal(v, taken[k]) for k, v in trainer.agent.actor.state_dict().items())
    # a critic warm-up longer than the run: the critic learns, the student's actor stays exactly as loaded
    warm = Trainer(dataclasses.replace(cfg, critic_warmup_updates=10_000), tmp_path / "warm", progress=False)
    critic0 = {k: v.clone() for k, v in warm.agent.critic.state_dict().items()}
    warm.run()
    assert warm.agent.num_updates > 0 and warm.agent.num_actor_updates == 0
    assert any(not torch.equal(v, critic0[k]) for k, v in warm.agent.critic.state_dict().items())
    for net in (warm.agent.actor, warm.agent.actor_target):
        for key, value in net.state_dict().items():
            assert torch.equal(value, taken[key]), key
    loaded = student.policy.normalizers.state_dict()  # what the frozen actor reads is normalised as it learnt it
    for key, value in warm.agent.policy.normalizers.state_dict().items():
        assert torch.equal(value, loaded[key]) != key.startswith("state."), key  # the critic's state learns
    assert any(not torch.equal(v, loaded[k]) for k, v in trainer.agent.policy.normalizers.state_dict().items()
               if not k.startswith("state."))  # without the warm-up every normaliser learns
    # refused before the run directory exists: another task, another architecture, no run at all
    push = dataclasses.replace(cfg, env=cfg.env.replace(task="push"))
    bigger = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, rnn_hidden_dim=32))
    missing = dataclasses.replace(cfg, init_actor=str(tmp_path / "nowhere"))
    depth = dataclasses.replace(cfg, env=cfg.env.replace(image_kind="depth"))
    for bad, match in ((push, r"'reach' run and this run is 'push'"), (bigger, r"rnn_hidden_dim: 32 vs 16"),
                       (depth, "read rgb images and this run's camera gives depth"),
                       (missing, "--init-actor")):
        with pytest.raises(ValueError, match=match):
            Trainer(bad, tmp_path / "refused", progress=False)
        assert not (tmp_path / "refused").exists()
    # another camera view fits the weights: allowed (fine-tuning to a new lens), with a warning naming it
    capsys.readouterr()
    Trainer(dataclasses.replace(cfg, env=cfg.env.replace(camera_fovy=40)), tmp_path / "lens", progress=False)._close()
    assert "trained with another camera view (this run vs it): camera_fovy: 40.0 vs None" in capsys.readouterr().err


def test_warnings_name_the_distill_command(tmp_path, monkeypatch, capsys):
    import os

    monkeypatch.setattr(os, "getloadavg", lambda: (9.0, 9.0, 9.0))
    Distiller(tiny(torch_threads=1), tmp_path / "busy", progress=False).close()
    assert "robo-asym distill: warning: the cores are busy" in capsys.readouterr().err
