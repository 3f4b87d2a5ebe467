"""Ray scale-out against a real head node on the loopback address: distributed evaluation equals
the serial backend, a sweep resumes after a Ctrl-C, and a local Ray is started and shut down."""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from robo_asym.config import load_preset
from robo_asym.distributed.session import check_address, ray_session, worker_env
from robo_asym.distributed.sweep import (
    TrialUnfinished,
    _is_unfinished,
    absolute_grid,
    absolute_paths,
    parse_grid,
    parse_seeds,
    run_trial,
    sweep_main,
)
from robo_asym.evaluation.cli import eval_main
from robo_asym.train.loop import Trainer

RAY = str(Path(sys.executable).with_name("ray"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def head():
    """``ray start --head`` on 127.0.0.1 with 2 CPUs; stopped at the end of the module. The test cluster runs
    without Ray's token authentication. On a fresh machine whose ~/.ray folder exists but holds no token
    (the suite's earlier Ray use leaves it so), Ray 2.61's ``ray start --head`` otherwise fails: "token
    authentication is enabled but no authentication token was found". Drivers and workers inherit the
    setting from this process."""
    env = pytest.MonkeyPatch()
    env.setenv("RAY_AUTH_MODE", "disabled")
    port = _free_port()
    try:
        started = subprocess.run([RAY, "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port),
                                  "--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats"],
                                 capture_output=True, text=True, timeout=120)
        assert started.returncode == 0, \
            f"ray start --head failed:\n{started.stdout[-2000:]}\n{started.stderr[-2000:]}"
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([RAY, "stop", "--force"], capture_output=True, timeout=120)
        env.undo()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs") / "debug"
    Trainer(load_preset("debug"), d, progress=False).run()
    return d


@pytest.mark.slow
def test_eval_on_a_ray_cluster_equals_the_serial_backend(head, run_dir, tmp_path):
    args = [str(run_dir), "--expert", "reach", "--splits", "train,heldout", "--episodes", "3", "--seed", "4"]
    assert eval_main(args + ["--out", str(tmp_path / "serial")]) == 0
    assert eval_main(args + ["--out", str(tmp_path / "ray"), "--backend", "ray", "--ray-address", head,
                             "--num-workers", "2"]) == 0
    serial = json.loads((tmp_path / "serial" / "eval.json").read_text())
    ray_ = json.loads((tmp_path / "ray" / "eval.json").read_text())
    assert serial["runs"] == ray_["runs"]
    assert ray_["runs"]["expert:reach"]["splits"]["train"]["success_rate"] == 1.0
    import ray

    assert not ray.is_initialized()  # the driver left the cluster; the cluster itself stays up
    out = subprocess.run([RAY, "status", "--address", head], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0


@pytest.mark.slow
def test_a_sweep_resumes_after_ctrl_c_and_reports_across_seeds(head, tmp_path):
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "robo_asym.cli", "sweep", "--preset", "debug", "--seeds", "0,1", "--out", str(out),
           "--ray-address", head, "--cpus-per-trial", "1", "--", "--eval-every", "500", "--total-steps", "2000",
           "--torch-threads", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    ckpts = [out / "runs" / f"seed-{s}" / "checkpoints" / "latest.pt" for s in (0, 1)]
    deadline = time.monotonic() + 240
    while not any(p.is_file() for p in ckpts) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C at the terminal: the whole process group
    assert proc.wait(timeout=120) == 130, proc.stderr.read().decode()[-2000:]  # interrupted, not a success
    assert "every running trial stops at its next episode boundary" in proc.stderr.read().decode()
    # the trial actors are the cluster's processes, not the terminal's: the stop file reached them, and each
    # checkpointed at its next episode boundary instead of running on to the end (Tune's own Ctrl-C lets
    # them run for a grace period of 10 s, which finished both of these short trials on a fast machine)
    summaries = [out / "runs" / f"seed-{s}" / "summary.json" for s in (0, 1)]
    assert not any(p.is_file() for p in summaries), "a trial finished after the Ctrl-C"
    assert not (out / "stop-requested").exists()

    assert sweep_main(["--resume", str(out), "--ray-address", head]) == 0
    for s in summaries:
        assert json.loads(s.read_text())["final"]["stopped_by"] == "total_steps"
    for s in (0, 1):  # each run's curve lists every evaluation step once (resumed, not spliced or restarted)
        steps = [json.loads(line)["env_steps"] for line in (out / "runs" / f"seed-{s}" / "metrics.jsonl")
                 .read_text().splitlines() if "eval/train/success_rate" in line]
        assert steps == sorted(set(steps)) and steps[-1] == 2000
    report = json.loads((out / "sweep.json").read_text())
    final = report["configs"]["debug"]["final"]["train"]
    assert final["n"] == 2 and final["env_steps"] == [2000]
    assert (out / "sweep.png").stat().st_size > 5000 and "| debug | train |" in (out / "sweep.md").read_text()

    # the same report from the finished runs alone, without Ray or Tune's state
    shutil.rmtree(out / "tune")
    (out / "sweep.json").unlink()
    assert sweep_main(["--report", str(out)]) == 0
    assert json.loads((out / "sweep.json").read_text())["configs"]["debug"]["final"]["train"] == final


@pytest.mark.slow
def test_ray_collection_survives_a_killed_worker_and_keeps_only_whole_episodes(head, tmp_path):
    """``--collector ray``: a worker killed mid-episode is replaced, its partial episode never reaches
    the replay, and the run finishes."""
    import dataclasses

    import ray

    cfg = dataclasses.replace(load_preset("debug"), collector="ray", num_envs=2, total_steps=500, demo_episodes=2)
    trainer = Trainer(cfg, tmp_path / "run", progress=False, ray_address=head)
    added: list[int] = []
    on_end = trainer._on_episode_end

    def kill_after_first_round(episodes, *args, **kwargs):
        added.append(len(episodes))
        if len(added) == 1:  # the next round is already in flight: kill worker 0 mid-episode
            ray.kill(trainer.pool.actors[0])
        on_end(episodes, *args, **kwargs)

    trainer._on_episode_end = kill_after_first_round
    summary = trainer.run()
    assert summary["collect/workers_replaced"] == 1.0
    assert added[0] == 2 and added.count(1) == 1 and set(added) == {1, 2}  # one episode dropped, once
    replay = trainer.replay
    assert replay.num_episodes == sum(added) and summary["env_steps"] == 50 * sum(added) >= 500
    assert replay.num_demo_episodes == 2  # the first round ran the expert on both workers
    # the last round acted with the weights sent before the previous round's updates: 0.1 updates per
    # step x 100 steps (50 after the round with the dropped episode)
    assert summary["collect/weight_lag_updates"] in (5.0, 10.0)
    assert not ray.is_initialized()  # the run left the cluster


@pytest.mark.slow
def test_a_ray_collected_run_resumes_with_new_worker_streams(head, tmp_path):
    import dataclasses

    cfg = dataclasses.replace(load_preset("debug"), collector="ray", num_envs=2, total_steps=300, save_replay=True)
    first = Trainer(cfg, tmp_path / "run", progress=False, ray_address=head)
    first.run()
    assert first.pool.rng_states() == [{"ray_generation": 1}] * 2
    again = Trainer(None, tmp_path / "run", resume=True, total_steps=500, progress=False, ray_address=head)
    assert again.env_steps == 300 and again.replay.num_episodes == 6 and again.pool.generation == 1
    summary = again.run()
    assert summary["env_steps"] == 500 and again.replay.num_episodes == 10
    with pytest.raises(ValueError, match="written by the in-process collector"):
        again.pool.set_rng_states([{"bit_generator": "PCG64"}, {"bit_generator": "PCG64"}])


def test_a_local_ray_is_started_and_shut_down():
    import ray

    with ray_session(None, num_cpus=1) as r:
        assert r.cluster_resources()["CPU"] == 1
    assert not ray.is_initialized()


def test_a_time_limited_trial_is_not_finished_and_its_resume_continues_the_run(tmp_path):
    # Tune keeps a trial that returned as done, so ``sweep --resume`` would never continue one stopped
    # by --time-limit-minutes: the trial must raise instead, and the next call resume its run directory
    d = tmp_path / "trial"
    argv = ["--preset", "debug", "--total-steps", "2000", "--time-limit-minutes", "0.0001", "--torch-threads", "1"]
    with pytest.raises(TrialUnfinished, match="stopped by time_limit"):
        run_trial(argv, str(d))
    first = json.loads((d / "summary.json").read_text())["final"]["env_steps"]
    (d / "kept.txt").touch()  # a new run (--overwrite) would replace the directory
    with pytest.raises(TrialUnfinished, match="stopped by time_limit"):
        run_trial(argv, str(d))
    # (whether each 6 ms sitting gets an episode in before its limit depends on the machine's load)
    assert (d / "kept.txt").is_file() and first <= json.loads((d / "summary.json").read_text())["final"]["env_steps"]
    # how Tune hands the error back (wrapped), against a real failure
    assert _is_unfinished(RuntimeError("ray::_Inner.train() RayTaskError(TrialUnfinished): train stopped by ..."))
    assert not _is_unfinished(RuntimeError("train exited with status 1 in runs/x"))


def test_a_sweep_gives_its_trials_absolute_paths_and_its_directory_setting(tmp_path, monkeypatch):
    # a joined cluster's workers start elsewhere: relative files in the train arguments must not move
    monkeypatch.chdir(tmp_path)
    args = ["--init-encoder", "enc.pt", "--splits-file=my.json", "--init-actor", "", "--seed", "3", "--batch-size", "8",
            "--init_actor", "runs/a"]
    assert absolute_paths(args) == ["--init-encoder", str(tmp_path / "enc.pt"), f"--splits-file={tmp_path / 'my.json'}",
                                    "--init-actor", "", "--seed", "3", "--batch-size", "8",
                                    "--init_actor", str(tmp_path / "runs" / "a")]
    (tmp_path / "real.pt").touch()
    (tmp_path / "link.pt").symlink_to(tmp_path / "real.pt")  # the name given, not where a link points today
    assert absolute_paths(["--init-encoder", "link.pt"])[1] == str(tmp_path / "link.pt")
    assert absolute_grid(parse_grid(["init-encoder=a.pt,b.pt", "critic=state"])) == {
        "init_encoder": [str(tmp_path / "a.pt"), str(tmp_path / "b.pt")], "critic": ["state"]}
    monkeypatch.setenv("RAY_CHDIR_TO_TRIAL_DIR", "0")
    assert worker_env()["RAY_CHDIR_TO_TRIAL_DIR"] == "0"


def test_bad_sweep_and_address_input_is_refused_before_ray_starts(tmp_path, capsys):
    with pytest.raises(ValueError, match="--ray-address must be 'auto' or HOST:PORT"):
        check_address("localhost")
    with pytest.raises(ValueError, match="--grid takes FIELD=V1,V2"):
        parse_grid(["critic"])
    with pytest.raises(ValueError, match="--seeds needs one or more distinct seeds"):
        parse_seeds("1,1")
    assert sweep_main(["--preset", "debug", "--out", str(tmp_path / "s"), "--grid", "critic=state,nonsense"]) == 2
    err = capsys.readouterr().err
    assert "trial 'critic=nonsense seed=0'" in err and not (tmp_path / "s").exists()
    assert sweep_main(["--preset", "nope", "--out", str(tmp_path / "s")]) == 2
    assert "unknown preset 'nope'; valid:" in capsys.readouterr().err


def test_import_robo_asym_does_not_import_ray():
    code = ("import sys, robo_asym, robo_asym.evaluation.cli, robo_asym.train.loop, robo_asym.distributed.sweep; "
            "print('ray' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "False", out.stderr[-2000:]


def test_a_trial_does_not_start_once_the_sweep_was_interrupted(tmp_path):
    stop = tmp_path / "stop-requested"
    stop.touch()
    argv = ["--preset", "debug", "--total-steps", "2000", "--torch-threads", "1"]
    with pytest.raises(TrialUnfinished, match="interrupted before") as err:
        run_trial(argv, str(tmp_path / "trial"), str(stop))
    assert err.value.interrupted and not (tmp_path / "trial").exists()
