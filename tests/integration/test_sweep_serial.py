"""``robo-asym sweep --serial``: the trials one after another in this process, without Ray, seed by seed;
a Ctrl-C checkpoints the running trial, and ``--resume --serial`` finishes the sweep with the same report."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from robo_asym.distributed.sweep import SweepSpec, serial_order, sweep_main


def test_serial_order_is_seed_by_seed():
    spec = SweepSpec(preset="debug", seeds=[2, 0], grid={"critic": ["state", "history"]})
    assert [t.name for t in serial_order(spec)] == [
        "critic=state seed=2", "critic=history seed=2", "critic=state seed=0", "critic=history seed=0"]


@pytest.mark.slow
def test_a_serial_sweep_checkpoints_on_ctrl_c_and_resumes_to_the_same_report(tmp_path):
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "robo_asym.cli", "sweep", "--serial", "--preset", "debug", "--seeds", "0,1",
           "--out", str(out), "--", "--eval-every", "500", "--total-steps", "2000", "--torch-threads", "1",
           "--save-replay"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    first = out / "runs" / "seed-0"
    deadline = time.monotonic() + 240
    while not (first / "checkpoints" / "latest.pt").is_file() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C at the terminal
    assert proc.wait(timeout=120) == 130, proc.stderr.read().decode()[-2000:]
    err = proc.stderr.read().decode()
    assert "resume with robo-asym sweep --resume" in err and "--serial" in err
    assert not (first / "summary.json").is_file() or json.loads((first / "summary.json").read_text())["final"][
        "stopped_by"] != "total_steps"
    assert not (out / "runs" / "seed-1").exists()  # one trial at a time: the second had not started

    assert sweep_main(["--resume", str(out), "--serial"]) == 0
    for s in (0, 1):  # each run's curve lists every evaluation step once (resumed, not restarted or spliced)
        run = out / "runs" / f"seed-{s}"
        assert json.loads((run / "summary.json").read_text())["final"]["stopped_by"] == "total_steps"
        steps = [json.loads(line)["env_steps"] for line in (run / "metrics.jsonl").read_text().splitlines()
                 if "eval/train/success_rate" in line]
        assert steps == sorted(set(steps)) and steps[-1] == 2000
    report = json.loads((out / "sweep.json").read_text())
    assert report["configs"]["debug"]["final"]["train"]["n"] == 2
    assert "| debug | train |" in (out / "sweep.md").read_text()
    assert sweep_main(["--resume", str(out), "--serial"]) == 0  # finished trials are kept, not rerun
    assert json.loads((out / "sweep.json").read_text())["configs"]["debug"]["final"] == report["configs"]["debug"][
        "final"]


def test_serial_refuses_a_ray_address(tmp_path, capsys):
    assert sweep_main(["--serial", "--ray-address", "auto", "--preset", "debug", "--out", str(tmp_path / "s")]) == 2
    assert "--serial runs without Ray" in capsys.readouterr().err and not (tmp_path / "s").exists()
