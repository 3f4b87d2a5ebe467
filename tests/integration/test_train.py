"""The train command end to end, CI-sized: every critic variant and actor kind, resume, stops, errors."""

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from robo_asym.config import TrainConfig, load_preset
from robo_asym.envs import EnvConfig, get_task
from robo_asym.train.checkpoint import SCHEMA_VERSION, load_checkpoint
from robo_asym.train.cli import train_main
from robo_asym.train.loop import Trainer, TrainingStopped, read_metrics


def tiny(**changes) -> TrainConfig:
    cfg = load_preset("debug")
    agent_changes = {k: changes.pop(k) for k in list(changes) if k in ("actor", "critic", "algo", "core", "bc_weight")}
    env_changes = {k: changes.pop(k) for k in list(changes) if k in {f.name for f in dataclasses.fields(EnvConfig)}}
    return dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, **agent_changes),
                               env=cfg.env.replace(**env_changes), **changes)


#: The reference for the exact-resume tests: one uninterrupted run, trained once per session.
RESUME_CFG = dict(total_steps=400, checkpoint_every=200, save_replay=True, eval_every=100)


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("straight") / "run"
    Trainer(tiny(**RESUME_CFG), run, progress=False).run()
    return run


@pytest.mark.slow
@pytest.mark.parametrize(
    "kinds",
    [
        {"critic": "state"},
        {"critic": "history-state"},
        {"critic": "history"},
        {"actor": "frame-stack"},
        {"actor": "state"},
        {"algo": "ddpg", "core": "lstm"},
    ],
)
def test_short_run_writes_checkpoint_and_metrics(tmp_path, kinds):
    summary = Trainer(tiny(total_steps=200, **kinds), tmp_path / "run", progress=False).run()
    assert summary["env_steps"] == 200 and summary["updates"] > 0
    for name in ("config.json", "metrics.jsonl", "summary.json", "checkpoints/latest.pt", "checkpoints/final.pt"):
        assert (tmp_path / "run" / name).is_file(), name
    rows = read_metrics(tmp_path / "run")
    assert rows[-1]["env_steps"] == 200 and "eval/train/success_rate" in rows[-1]
    assert all(np.isfinite(rows[-1][k]) for k in ("losses/critic",))
    cfg = json.loads((tmp_path / "run" / "config.json").read_text())
    assert cfg["seed"] == 0 and cfg["version"] and cfg["revision"]
    ckpt = load_checkpoint(tmp_path / "run")
    assert ckpt["config"]["agent"][next(iter(kinds))] == next(iter(kinds.values()))


def _actor_params(run_dir):
    ck = load_checkpoint(run_dir / "checkpoints" / "final.pt")
    return ck["agent"]["actor"], ck["env_steps"]


@pytest.mark.slow
def test_resume_continues_exactly_with_saved_replay(tmp_path, straight_run):
    cfg = tiny(**RESUME_CFG)
    Trainer(dataclasses.replace(cfg, total_steps=200), tmp_path / "split", progress=False).run()
    assert load_checkpoint(tmp_path / "split")["env_steps"] == 200
    # Give the checkpoint the oldest layout (schema 1: no schema key, the env options flat in the
    # config, one replay.npz, no replay_file or evals): those runs must resume exactly too.
    ckdir = tmp_path / "split" / "checkpoints"
    payload = torch.load(ckdir / "latest.pt", weights_only=False)
    assert payload.pop("schema") == SCHEMA_VERSION
    payload["config"] = {**{k: v for k, v in payload["config"].items() if k != "env"}, **payload["config"]["env"]}
    for key in ("group_strength", "groups", "obs_mode"):  # schema 1 had no such options
        payload["config"].pop(key)
    (ckdir / payload.pop("replay_file")).rename(ckdir / "replay.npz")
    payload.pop("evals")
    torch.save(payload, ckdir / "latest.pt")
    Trainer(None, tmp_path / "split", resume=True, total_steps=400, progress=False).run()
    assert [p.name for p in ckdir.glob("replay*.npz")] == ["replay-0000000400.npz"]
    a, steps_a = _actor_params(straight_run)
    b, steps_b = _actor_params(tmp_path / "split")
    assert steps_a == steps_b == 400
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    steps = [r["env_steps"] for r in read_metrics(tmp_path / "split")]
    assert steps == sorted(steps) and steps[-1] == 400  # the resumed run appended, continuing the count


def _sigint_on_update(monkeypatch, tr, when, times=1):
    """Send this process SIGINT ``times`` times from inside the first agent update for which
    ``when()`` is true, as a Ctrl-C in the middle of an update would."""
    real = tr.agent.update
    fired = {"done": False}

    def update(*a, **k):
        if not fired["done"] and when():
            fired["done"] = True
            for _ in range(times):
                os.kill(os.getpid(), signal.SIGINT)
        return real(*a, **k)

    monkeypatch.setattr(tr.agent, "update", update)


def test_ctrl_c_finishes_the_episode_and_checkpoints_there(tmp_path, monkeypatch):
    before = signal.getsignal(signal.SIGINT)  # Python's handler, or SIG_IGN when started in the background
    tr = Trainer(tiny(total_steps=300), tmp_path / "run", progress=False)
    _sigint_on_update(monkeypatch, tr, lambda: tr.env_steps > 130)
    with pytest.raises(TrainingStopped) as err:
        tr.run()
    assert err.value.exit_code == 130 and "episode boundary" in str(err.value)
    ck = load_checkpoint(tmp_path / "run" / "checkpoints" / "latest.pt")
    episode_steps = tr.cfg.num_envs * tr.task.max_episode_steps
    assert ck["env_steps"] % episode_steps == 0 and 130 < ck["env_steps"] < 300
    assert ck["episodes"] * tr.task.max_episode_steps == ck["env_steps"]
    assert signal.getsignal(signal.SIGINT) is before  # the run's handler is gone again


def test_second_ctrl_c_stops_at_once_and_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    tr = Trainer(tiny(total_steps=400, checkpoint_every=200), tmp_path / "run", progress=False)
    _sigint_on_update(monkeypatch, tr, lambda: tr.env_steps > 250, times=2)
    with pytest.raises(TrainingStopped) as err:
        tr.run()
    assert err.value.exit_code == 130 and "stopped at once" in str(err.value) and "is kept" in str(err.value)
    assert load_checkpoint(tmp_path / "run" / "checkpoints" / "latest.pt")["env_steps"] == 200


def test_a_stop_file_stops_a_run_in_a_thread_at_the_episode_boundary(tmp_path):
    """``--stop-file``: the stop request of a run that receives no signals (a Ray Tune trial runs in a
    thread of its actor): it checkpoints at the first episode boundary after the file appears."""
    import threading

    stop = tmp_path / "stop-requested"
    stop.touch()
    codes: list[int] = []
    args = ["--preset", "debug", "--out", str(tmp_path / "run"), "--total-steps", "300", "--no-progress",
            "--stop-file", str(stop)]
    t = threading.Thread(target=lambda: codes.append(train_main(args)))
    t.start()
    t.join(timeout=300)
    assert codes == [130]
    cfg = load_preset("debug")
    task_steps = cfg.num_envs * get_task(cfg.task).max_episode_steps  # one episode of every env
    assert load_checkpoint(tmp_path / "run" / "checkpoints" / "latest.pt")["env_steps"] == task_steps
    assert not (tmp_path / "run" / "summary.json").exists()
    stop.unlink()  # the file gone, the resumed run (watching it again) finishes
    assert train_main(["--resume", str(tmp_path / "run"), "--no-progress", "--stop-file", str(stop)]) == 0
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["final"]["stopped_by"] == "total_steps"


@pytest.mark.slow
def test_resume_after_ctrl_c_continues_exactly(tmp_path, monkeypatch, straight_run):
    cfg = tiny(**RESUME_CFG)
    tr = Trainer(cfg, tmp_path / "split", progress=False)
    _sigint_on_update(monkeypatch, tr, lambda: tr.env_steps > 230)
    with pytest.raises(TrainingStopped):
        tr.run()
    assert load_checkpoint(tmp_path / "split")["env_steps"] == 250  # the episode boundary after 230
    Trainer(None, tmp_path / "split", resume=True, progress=False).run()
    a, steps_a = _actor_params(straight_run)
    b, steps_b = _actor_params(tmp_path / "split")
    assert steps_a == steps_b == 400
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    assert sorted((tmp_path / "split" / "checkpoints").glob("replay*.npz")) == [
        tmp_path / "split" / "checkpoints" / "replay-0000000400.npz"]  # older replay files are cleaned up
    summary = json.loads((tmp_path / "split" / "summary.json").read_text())
    assert summary["evals"] == json.loads((straight_run / "summary.json").read_text())["evals"]
    # total_steps is a multiple of eval_every: the final evaluation is the scheduled one, listed once
    assert [e["env_steps"] for e in summary["evals"]] == [100, 200, 300, 400]
    eval_rows = [r["env_steps"] for r in read_metrics(tmp_path / "split") if "eval/train/success_rate" in r]
    assert eval_rows == [100, 200, 300, 400]
    assert summary["final"]["eval/train/success_rate"] == summary["evals"][-1]["eval/train/success_rate"]


@pytest.mark.slow
def test_ctrl_c_at_the_terminal_with_env_workers(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group, env workers included: they must survive it,
    so that the trainer can finish the episode and checkpoint."""
    run = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "robo_asym.cli", "train", "--preset", "debug", "--num-envs", "2",
         "--total-steps", "1000000", "--no-progress", "--out", str(run)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 240
        while not (run / "metrics.jsonl").is_file() or not (run / "metrics.jsonl").read_text().strip():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no metrics row within 240 s"
            time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "interrupted at" in err and "Traceback" not in err
    ck = load_checkpoint(run / "checkpoints" / "latest.pt")
    assert ck["env_steps"] > 0 and ck["env_steps"] % (2 * 50) == 0


def test_resume_drops_metric_rows_logged_after_its_checkpoint(tmp_path):
    cfg = tiny(total_steps=200, checkpoint_every=100)
    Trainer(cfg, tmp_path / "run", progress=False).run()
    path = tmp_path / "run" / "metrics.jsonl"
    rows = read_metrics(tmp_path / "run")
    stale = {**rows[-1], "env_steps": 10_000}  # as if a crash came after this row but before a checkpoint
    path.write_text(path.read_text() + json.dumps(stale) + "\n")
    Trainer(None, tmp_path / "run", resume=True, total_steps=300, progress=False).run()
    steps = [r["env_steps"] for r in read_metrics(tmp_path / "run")]
    assert 10_000 not in steps and steps == sorted(steps) and steps[-1] == 300


def test_nonfinite_loss_stops_and_keeps_last_good_checkpoint(tmp_path, monkeypatch):
    from robo_asym.algorithms.td3 import NonFiniteLossError

    tr = Trainer(tiny(total_steps=400, checkpoint_every=200), tmp_path / "run", progress=False)
    real = tr.agent.update

    def poisoned(*a, **k):
        if tr.env_steps > 250:
            raise NonFiniteLossError("losses/critic", float("nan"))
        return real(*a, **k)

    monkeypatch.setattr(tr.agent, "update", poisoned)
    with pytest.raises(TrainingStopped) as err:
        tr.run()
    assert err.value.exit_code == 3 and "losses/critic" in str(err.value)
    assert load_checkpoint(tmp_path / "run" / "checkpoints" / "latest.pt")["env_steps"] == 200


@pytest.mark.slow
def test_oracle_actor_learns_reach(tmp_path):
    """A learnability test that really learns: the state actor solves reach in a few thousand steps."""
    cfg = TrainConfig(
        env=EnvConfig(task="reach"), total_steps=3000, warmup_steps=500, batch_size=128, seq_len=1,
        updates_per_step=0.5,
        replay_capacity=10_000, eval_every=0, eval_episodes=20, eval_splits=("train",), log_every=1000,
        checkpoint_every=0, seed=1,
        agent=dataclasses.replace(load_preset("push-state").agent, mlp_hidden=(64, 64)),
    )
    summary = Trainer(cfg, tmp_path / "run", progress=False).run()
    assert summary["eval/train/success_rate"] >= 0.9


def test_cli_bad_inputs(tmp_path, capsys):
    assert train_main(["--preset", "nope", "--out", str(tmp_path / "a")]) == 2
    assert "unknown preset 'nope'" in capsys.readouterr().err
    assert train_main(["--preset", "debug", "--critic", "oracle", "--out", str(tmp_path / "b")]) == 2
    assert "critic" in capsys.readouterr().err
    assert train_main(["--preset", "debug", "--actor", "transformer", "--out", str(tmp_path / "c")]) == 2
    assert train_main(["--preset", "debug", "--total-steps", "0", "--out", str(tmp_path / "d")]) == 2
    assert "--total-steps must be a whole number >= 1, got 0" in capsys.readouterr().err
    assert train_main(["--preset", "debug", "--batch-size", "-1", "--out", str(tmp_path / "e")]) == 2
    assert train_main(["--preset", "debug"]) == 2  # no --out
    for name in "abcde":
        assert not (tmp_path / name).exists()  # nothing written for rejected input


def test_existing_run_is_not_overwritten(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "notes.txt").write_text("keep me")
    assert train_main(["--preset", "debug", "--out", str(run)]) == 2
    out = capsys.readouterr()
    assert "already exists" in out.err and "replay:" not in out.out  # refused before anything else is said
    assert (run / "notes.txt").read_text() == "keep me"


def test_unreadable_and_mismatched_checkpoints(tmp_path):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "latest.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="unreadable or corrupt"):
        Trainer(None, run, resume=True, progress=False)
    torch.save({"format": "something else"}, run / "checkpoints" / "latest.pt")
    with pytest.raises(ValueError, match="not a robo_asym training checkpoint"):
        Trainer(None, run, resume=True, progress=False)
    with pytest.raises(ValueError, match="does not exist"):
        Trainer(None, tmp_path / "missing", resume=True, progress=False)


def test_replay_that_does_not_fit_is_refused_before_training(tmp_path):
    cfg = tiny(image_size=256, replay_capacity=50_000_000)
    with pytest.raises(ValueError, match="GiB"):
        Trainer(cfg, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_emulated_bfloat16_is_refused_before_anything_is_written(tmp_path, monkeypatch, capsys):
    import robo_asym.train.loop as loop

    cfg = tiny()
    cfg = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, encoder_precision="bfloat16"))
    assert loop.native_bfloat16(torch.device("cpu")) in (True, False)  # this torch can tell
    monkeypatch.setattr(loop, "native_bfloat16", lambda device: False)  # an AVX2-only CPU
    with pytest.raises(ValueError, match="needs native bfloat16 on cpu .*use --encoder-precision float32"):
        Trainer(cfg, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match="on cuda: this one lacks compute capability 8.0"):  # e.g. a V100
        loop.check_encoder_precision("bfloat16", torch.device("cuda"))
    # float32 is never refused, and bfloat16 goes ahead where it is native (or torch cannot tell)
    loop.check_encoder_precision("float32", torch.device("cpu"))
    for answer in (True, None):
        monkeypatch.setattr(loop, "native_bfloat16", lambda device, a=answer: a)
        loop.check_encoder_precision("bfloat16", torch.device("cpu"))


def test_in_run_evaluation_acts_with_the_configured_weights(tmp_path, monkeypatch):
    import robo_asym.train.loop as loop

    used = []

    class Spy(loop.AgentPolicy):
        def __init__(self, agent, weights="online"):
            used.append(weights)
            super().__init__(agent, weights)

    monkeypatch.setattr(loop, "AgentPolicy", Spy)
    Trainer(tiny(total_steps=100, eval_weights="target", rerun_every=1), tmp_path / "run", progress=False).run()
    assert len(used) >= 3 and set(used) == {"target"}  # two recorded episodes and the evaluation
    assert len(list((tmp_path / "run" / "recordings").glob("*.rrd"))) == 2
    with pytest.raises(ValueError, match=r"unknown eval_weights 'ema'; valid: \['online', 'target'\]"):
        tiny(eval_weights="ema")


def test_rerun_recordings_during_training(tmp_path):
    Trainer(tiny(total_steps=200, rerun_every=2), tmp_path / "run", progress=False).run()
    recs = sorted((tmp_path / "run" / "recordings").glob("*.rrd"))
    assert len(recs) == 2 and all(r.stat().st_size > 10_000 for r in recs)  # after episodes 2 and 4


@pytest.mark.slow
def test_vectorised_workers_match_one_env_per_seed(tmp_path):
    """num_envs=2 runs in worker processes (AsyncVectorEnv); env i is seeded like a single env would be."""
    from robo_asym.train.collect import EnvPool

    world = EnvConfig(task="reach", image_size=32, randomization="train")
    pool = EnvPool(world, 2, seed=11)
    single = EnvPool(world, 1, seed=12)
    obs, info = pool.reset()
    obs1, _ = single.reset()
    assert obs["image"].shape == (2, 32, 32, 3) and len(info["domain"]) == 2
    np.testing.assert_array_equal(obs["image"][1], obs1["image"][0])  # worker 1 got seed 11 + 1
    a = np.zeros((2, 4), np.float32)
    o2, r, done, _ = pool.step(a)
    o1, *_ = single.step(a[:1])
    np.testing.assert_array_equal(o2["state"][1], o1["state"][0])
    states = pool.rng_states()
    pool.set_rng_states(states)
    pool.close()
    single.close()
    summary = Trainer(tiny(total_steps=200, num_envs=2), tmp_path / "run", progress=False).run()
    assert summary["env_steps"] == 200


@pytest.mark.slow
def test_demo_episodes_seed_the_replay_with_expert_episodes(tmp_path):
    """The first demo_episodes episodes are the scripted expert's (they succeed); then the agent acts."""
    cfg = tiny(task="push", total_steps=150, warmup_steps=0, demo_episodes=2, demo_noise=0.05,
               eval_every=0, eval_episodes=1, eval_splits=("train",), actor="state",
               demo_fraction=0.5, bc_weight=1.0, log_every=50)
    tr = Trainer(cfg, tmp_path / "run", progress=False)
    tr.run()
    assert tr.replay.num_episodes == 3 and tr.replay.num_demo_episodes == 2
    assert any("losses/bc" in row for row in read_metrics(tmp_path / "run"))  # half of each batch is demos
    ag = tr.replay.state_dict()["obs.achieved_goal"]
    dg = tr.replay.state_dict()["obs.desired_goal"]
    final_dist = np.linalg.norm(ag[:3, 50] - dg[:3, 50], axis=-1)
    moved = np.linalg.norm(ag[:3, 50] - ag[:3, 0], axis=-1)
    assert (final_dist[:2] < 0.05).all() and (moved[:2] > 0.02).all()  # the demos pushed the block home
    assert list(tr.recent_success)[:2] == [1.0, 1.0]


def test_bad_demo_settings_are_refused():
    with pytest.raises(ValueError, match="demo_episodes"):
        tiny(demo_episodes=-1)
    with pytest.raises(ValueError, match="demo_noise"):
        tiny(demo_noise=-0.5)
    with pytest.raises(ValueError, match="demo_fraction"):
        tiny(demo_episodes=4, demo_fraction=1.5)
    with pytest.raises(ValueError, match="need demonstrations; set demo_episodes > 0"):
        tiny(demo_episodes=0, bc_weight=1.0)
    with pytest.raises(ValueError, match="need demonstrations; set demo_episodes > 0"):
        tiny(demo_episodes=0, demo_fraction=0.25)


def test_time_limit_ends_the_run_normally(tmp_path):
    cfg = tiny(total_steps=100_000, time_limit_minutes=1e-6, checkpoint_every=0)
    summary = Trainer(cfg, tmp_path / "run", progress=False).run()
    assert summary["stopped_by"] == "time_limit" and summary["env_steps"] < 100_000
    assert (tmp_path / "run" / "checkpoints" / "final.pt").is_file()
    saved = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert saved["final"]["stopped_by"] == "time_limit"
    with pytest.raises(ValueError, match="time_limit_minutes"):
        tiny(time_limit_minutes=-1.0)


def test_resume_takes_its_own_time_limit(tmp_path, capsys):
    run = tmp_path / "run"
    first = Trainer(tiny(total_steps=200, checkpoint_every=100, save_replay=True), run, progress=False).run()
    assert train_main(["--resume", str(run), "--time-limit-minutes", "-1"]) == 2
    assert "--time-limit-minutes must be >= 0" in capsys.readouterr().err
    assert train_main(["--resume", str(run), "--critic", "history"]) == 2
    assert "only --total-steps, --time-limit-minutes and --device" in capsys.readouterr().err
    # A run started on a GPU ("cuda" in its config) goes on on this CPU with --device cpu.
    from robo_asym.train.checkpoint import save_checkpoint

    ck = load_checkpoint(run / "checkpoints" / "latest.pt")
    ck["config"] = {**ck["config"], "device": "cuda"}
    save_checkpoint(run / "checkpoints" / "latest.pt", {k: v for k, v in ck.items() if k not in ("path", "format")})
    if not torch.cuda.is_available():
        assert train_main(["--resume", str(run), "--no-progress"]) == 2
        assert "CUDA is not available" in capsys.readouterr().err
    assert train_main(["--resume", str(run), "--device", "tpu"]) == 2
    assert "unknown device 'tpu'" in capsys.readouterr().err
    args = ["--resume", str(run), "--device", "cpu", "--total-steps", "300", "--no-progress", "--time-limit-minutes"]
    assert train_main([*args, "1e-6"]) == 0  # this resume's limit stops it at its first episode boundary
    second = json.loads((run / "summary.json").read_text())["final"]
    assert second["stopped_by"] == "time_limit" and 200 <= second["env_steps"] < 300
    assert train_main([*args, "0"]) == 0  # and 0 (none) lets the next one finish
    ckpt = load_checkpoint(run)
    assert ckpt["env_steps"] == 300 and ckpt["config"]["time_limit_minutes"] == 0.0
    assert ckpt["config"]["device"] == "cpu"
    final = json.loads((run / "summary.json").read_text())["final"]
    # (whether the time-limited sitting got one episode in before its limit depends on the machine's load)
    assert final["stopped_by"] == "total_steps" and final["updates"] > second["updates"] >= first["updates"]
    # Throughput counts this process's updates against this process's update time, not the run's total.
    assert final["throughput/updates_per_s"] == pytest.approx(
        (final["updates"] - second["updates"]) / final["charts/update_s"])


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "robo_asym.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}, timeout=600)


@pytest.mark.slow
def test_splits_file_through_train_eval_and_resume(tmp_path):
    """A user's splits file: its names train and evaluate; the run stores the specs, so a resume in a
    fresh process (no --splits-file) still knows them; a bad file is refused before anything is written."""
    from robo_asym.randomisation import get_split

    train_groups = get_split("train").to_dict()["groups"]
    mine = {"bench": {"description": "our bench", "groups": {k: train_groups[k] for k in ("camera", "lighting")}},
            "bench-test": {"description": "our bench, test", "groups": {"camera": train_groups["camera"]}}}
    splits_file = tmp_path / "mine.json"
    splits_file.write_text(json.dumps(mine))
    run = tmp_path / "run"
    r = _cli("train", "--preset", "debug", "--splits-file", str(splits_file), "--randomization", "bench",
             "--eval-splits", "bench-test", "train", "--total-steps", "100", "--eval-every", "50",
             "--save-replay", "--out", str(run), "--no-progress")
    assert r.returncode == 0, r.stderr
    saved = json.loads((run / "config.json").read_text())["config"]
    assert saved["env"]["randomization"] == {"name": "bench", **mine["bench"]}
    assert saved["eval_split_specs"]["bench-test"] == {"name": "bench-test", **mine["bench-test"]}
    r = _cli("train", "--resume", str(run), "--total-steps", "200", "--no-progress")  # no --splits-file
    assert r.returncode == 0, r.stderr
    evals = json.loads((run / "summary.json").read_text())["evals"]
    assert [e["env_steps"] for e in evals] == [50, 100, 150, 200] and "eval/bench-test/success_rate" in evals[-1]
    r = _cli("eval", str(run), "--splits-file", str(splits_file), "--splits", "bench-test,heldout",
             "--episodes", "1", "--out", str(tmp_path / "eval"))
    assert r.returncode == 0, r.stderr
    report = json.loads((tmp_path / "eval" / "eval.json").read_text())
    assert set(report["splits"]) == {"bench-test", "heldout"}
    r = _cli("eval", str(run), "--splits", "bench-test", "--episodes", "1", "--out", str(tmp_path / "e2"))
    assert r.returncode == 2 and "unknown split(s) ['bench-test']" in r.stderr  # eval names need the file
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"x": {"groups": {"camera": {**train_groups["camera"], "position": [0.1, 0.0]}}}}))
    r = _cli("train", "--preset", "debug", "--splits-file", str(bad), "--out", str(tmp_path / "never"))
    assert r.returncode == 2 and "'x'" in r.stderr and "camera.position" in r.stderr and "lo <= hi" in r.stderr
    assert not (tmp_path / "never").exists()


def test_train_without_a_preset_says_so(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "x").write_text("")  # refused (exists), so nothing trains; the line comes first
    assert train_main(["--out", str(run)]) == 2
    err = capsys.readouterr().err
    assert "no --preset given: the TrainConfig defaults (task push, 100000 steps, critic state); presets: [" in err


def test_progress_without_a_terminal_writes_one_line_per_log_period():
    import io

    from robo_asym.logging import ProgressLine

    stream = io.StringIO()
    progress = ProgressLine(1000, stream=stream, every_steps=100)
    for steps in range(0, 1001, 2):  # an update every 2 steps, as a fast loop would call it
        progress.update(steps, {"sps": 50.0})
    lines = stream.getvalue().splitlines()
    assert len(lines) == 11  # steps 0, 100, ..., 1000: not one line per call
    assert "elapsed 0:00:00" in lines[1] and " eta " in lines[1]


def test_busy_cores_warning_names_the_load_and_the_remedy():
    from robo_asym.train.loop import busy_cores_warning

    assert busy_cores_warning(2, load=0.9, cpus=2, own=0.0) is None
    msg = busy_cores_warning(2, load=1.5, cpus=2, own=0.0)
    assert msg.startswith("the cores are busy (1-minute load average 1.5 on 2 CPUs); this run's 2 torch thread(s)")
    assert msg.endswith("pass --torch-threads 1 beside other jobs")
    # what this process's previous run (a serial sweep's last trial) left in the load is not other work
    assert busy_cores_warning(2, load=1.9, cpus=2, own=1.8) is None
    assert "1.9 on 2 CPUs, about 0.6 of it this process's previous run)" in busy_cores_warning(2, load=1.9, cpus=2,
                                                                                                 own=0.6)


def test_a_finished_run_counts_as_this_process_s_own_load(tmp_path, monkeypatch):
    """A serial sweep's second trial must not warn about its first: the run's own CPU use is recorded when it
    closes and decays as the kernel's 1-minute load average does."""
    from robo_asym.train import loop

    monkeypatch.setattr(loop, "_OWN_RUNS", {})
    assert loop.own_recent_load() == 0.0
    cfg = dataclasses.replace(load_preset("debug"), total_steps=100, warmup_steps=50, torch_threads=1)
    loop.Trainer(cfg, tmp_path / "run", progress=False).run()
    first = dict(loop._OWN_RUNS)
    assert 0.05 < first["busy"] <= os.cpu_count() + 1  # CPUs kept busy on average, the env workers included
    # a run of D seconds has raised the load average by busy * (1 - exp(-D/60)), not by busy
    ramp = first["busy"] * (1.0 - math.exp(-first["duration"] / 60.0))
    assert loop.own_recent_load(now=first["end"]) == pytest.approx(ramp)
    assert loop.own_recent_load(now=first["end"] + 60.0) == pytest.approx(ramp / math.e)
    # a second run adds its own ramp to what the first left, decayed over the second's duration
    loop.Trainer(dataclasses.replace(cfg, seed=1), tmp_path / "second", progress=False).run()
    second = loop._OWN_RUNS
    gap = second["end"] - second["duration"] - first["end"]  # between the first's close and the second's start
    prior = ramp * math.exp(-gap / 60.0)
    kept = math.exp(-second["duration"] / 60.0)
    assert second["load"] == pytest.approx(prior * kept + second["busy"] * (1.0 - kept), rel=1e-3)


def test_every_shipped_preset_is_a_valid_config():
    from robo_asym.config import available_presets

    names = available_presets()
    assert {"debug", "reach-pixels", "push-state", "push-pixels", "pick-state", "pick-pixels"} <= set(names)
    for name in names:
        cfg = load_preset(name)
        assert TrainConfig.from_dict(cfg.to_dict()).to_dict() == cfg.to_dict(), name  # what a run stores
    assert load_preset("pick-state").obs_mode == "state" and load_preset("pick-pixels").obs_mode == "pixels"
    assert load_preset("peek-push-percept").obs_mode == "percept"
    pick = load_preset("pick-percept")  # the controller of a composed pick policy
    assert (pick.task, pick.obs_mode, pick.agent.actor) == ("pick_and_place", "percept", "recurrent-percept")


def test_a_percept_run_renders_nothing_resumes_exactly_and_evaluates_on_percept(tmp_path):
    """The percept actor with the history-state critic on peek_push: the replay holds percept and no image, the
    env has no renderer, a resumed run ends where an uninterrupted one does, and evaluation (in-run and
    ``robo-asym eval``) runs it on percept."""
    from robo_asym.evaluation.cli import eval_main

    cfg = tiny(task="peek_push", actor="recurrent-percept", critic="history-state", burn_in=8, total_steps=240,
               warmup_steps=120, checkpoint_every=120, save_replay=True, eval_every=120)
    assert cfg.obs_mode == "percept" and cfg.env.obs_mode == "percept"
    straight = Trainer(cfg, tmp_path / "straight", progress=False)
    straight.run()
    assert "image" not in straight.replay._obs and straight.replay._obs["percept"].shape[-1] == 6
    assert straight.pool._env.unwrapped.renderer is None  # one env, in this process
    assert straight.obs_spec.percept_dim == 6 and straight.obs_spec.image_shape is None
    Trainer(dataclasses.replace(cfg, total_steps=120), tmp_path / "split", progress=False).run()
    Trainer(None, tmp_path / "split", resume=True, total_steps=240, progress=False).run()
    a, _ = _actor_params(tmp_path / "straight")
    b, _ = _actor_params(tmp_path / "split")
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    evals = [r for r in read_metrics(tmp_path / "straight") if "eval/train/success_rate" in r]
    assert evals and all(0.0 <= r["eval/train/peeked_rate"] <= 1.0 for r in evals)  # peek_push's events
    out, rrd = tmp_path / "eval", tmp_path / "rollout.rrd"
    argv = [str(tmp_path / "straight"), "--splits", "val", "--episodes", "2", "--out", str(out), "--rerun", str(rrd)]
    assert eval_main(argv) == 0
    assert rrd.stat().st_size > 0  # a recording of the percept episodes was written
    assert json.loads((out / "eval.json").read_text())["env"]["val"]["obs_mode"] == "percept"


def test_peek_push_trains_with_the_side_in_the_critic_state_and_demos_that_peek(tmp_path):
    cfg = tiny(task="peek_push", critic="history-state", burn_in=8, total_steps=240, warmup_steps=120,
               demo_episodes=2, demo_fraction=0.25, bc_weight=1.0)
    tr = Trainer(cfg, tmp_path / "run", progress=False)
    summary = tr.run()
    assert summary["env_steps"] == 240 and summary["updates"] > 0
    assert tr.obs_spec.state_dim == 28 and tr.replay._obs["state"].shape[-1] == 28
    from robo_asym import specs

    marker = slice(*specs.PEEK_STATE_LAYOUT["marker_xy"])
    for slot in np.flatnonzero(tr.replay._demo[: tr.replay._num_filled]):
        state = tr.replay._obs["state"][slot]
        grip_to_marker = np.linalg.norm(state[:, :2] - state[:, marker], axis=1)
        assert grip_to_marker.min() < 0.035  # the expert's demonstrations show the detour
