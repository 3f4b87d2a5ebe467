"""eval/learning_benchmark.py across sittings: an interrupted sitting keeps its segment for the resume."""

import importlib.util
import json
import os
import signal
from pathlib import Path

from robo_asym.train.loop import Trainer

ROOT = Path(__file__).resolve().parents[2]


def _benchmark():
    spec = importlib.util.spec_from_file_location("bench_under_test", ROOT / "eval" / "learning_benchmark.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_an_interrupted_sitting_keeps_its_segment_and_the_resume_adds_the_next(tmp_path, monkeypatch):
    bench = _benchmark()
    monkeypatch.chdir(tmp_path)  # its eval/results/<name>.json goes here, not into the checkout
    out = tmp_path / "run"
    episodes = [0]
    collect = Trainer._collect_episode

    def ctrl_c_after_the_second_episode(self, *args, **kwargs):
        info = collect(self, *args, **kwargs)
        episodes[0] += 1
        if episodes[0] == 2:
            os.kill(os.getpid(), signal.SIGINT)  # the real path: the trainer's handler, then a checkpoint
        return info

    monkeypatch.setattr(Trainer, "_collect_episode", ctrl_c_after_the_second_episode)
    args = ["--preset", "debug", "--final-episodes", "1", "--result-name", "bench-under-test"]
    assert bench.main([*args, "--out", str(out), "--total-steps", "250", "--torch-threads", "1"]) == 130
    partial = json.loads((out / "benchmark.json").read_text())
    assert partial["partial"] is True and partial["name"] == "bench-under-test"
    (first,) = partial["segments"]
    assert first["stopped_by"] == "interrupted" and (first["from_env_steps"], first["to_env_steps"]) == (0, 100)
    assert first["train_wall_s"] > 0 and first["revision"] and first["machine"]
    assert not (tmp_path / "eval" / "results").exists()  # no final evaluation for an interrupted sitting

    monkeypatch.setattr(Trainer, "_collect_episode", collect)
    assert bench.main(["--preset", "debug", "--final-episodes", "1", "--resume", str(out)]) == 0
    done = json.loads((out / "benchmark.json").read_text())
    assert "partial" not in done and done["name"] == "bench-under-test" and done["env_steps"] == 250
    assert [(s["from_env_steps"], s["to_env_steps"], s["stopped_by"]) for s in done["segments"]] == [
        (0, 100, "interrupted"), (100, 250, "total_steps")]
    assert done["train_wall_s"] == sum(s["train_wall_s"] for s in done["segments"])
    assert (tmp_path / "eval" / "results" / "bench-under-test.json").is_file()


def test_a_run_on_another_training_split_or_a_fine_tune_gets_a_result_file_of_its_own(tmp_path, monkeypatch):
    bench = _benchmark()
    monkeypatch.chdir(tmp_path)
    short = ["--preset", "debug", "--final-episodes", "1", "--total-steps", "60", "--warmup-steps", "30",
             "--torch-threads", "1"]
    for split in ("train", "none"):
        assert bench.main([*short, "--out", str(tmp_path / split), "--randomization", split]) == 0
    assert bench.main([*short, "--out", str(tmp_path / "ft"), "--init-actor", str(tmp_path / "train"),
                       "--critic-warmup-updates", "5"]) == 0
    names = sorted(p.name for p in (tmp_path / "eval" / "results").glob("*.json"))
    assert names == ["debug-state-recurrent-initactor-cwarm5-seed0.json", "debug-state-recurrent-rand-none-seed0.json",
                     "debug-state-recurrent-seed0.json"], names
