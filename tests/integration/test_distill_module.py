"""robo-asym distill --percept-module FILE: a DAgger student that sees a frozen perception module's estimate of
the block (a recurrent-percept actor), learns the teacher's actions on it, and exports as the composed policy."""

import dataclasses
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from eval_scripts import changed_module, few_update_module, load_eval_script

from robo_asym import specs
from robo_asym.cli import main as cli_main
from robo_asym.deploy import Policy
from robo_asym.deploy.export import load_agent, load_perception
from robo_asym.distill import Distiller
from robo_asym.distill import dagger as dagger_mod
from robo_asym.distill.cli import parse, preset_base
from robo_asym.evaluation.cli import eval_main
from robo_asym.io import file_sha256
from robo_asym.train.collect import EnvPool

SIZE = 32


@pytest.fixture(scope="module")
def module_file(tmp_path_factory):
    """A few-update probe with the gripper read-out (push, 32 px): a poor reader, far from the true block."""
    return few_update_module(tmp_path_factory.mktemp("module"), size=SIZE)


def student(module_file, **changes):
    """A seconds-long push module student (the debug preset's sizes, 32 px) on ``module_file``'s estimates."""
    base = preset_base("debug")
    fields = dict(agent=dataclasses.replace(base.agent, actor="recurrent-percept"),
                  env=base.env.replace(task="push", image_size=SIZE), percept_module=str(module_file),
                  iterations=2, episodes_per_iteration=2, updates_per_iteration=5, num_envs=2, batch_size=8,
                  seq_len=8, eval_episodes=1, eval_splits=("train",), eval_every=0, torch_threads=1)
    return dataclasses.replace(base, **{**fields, **changes})


@pytest.fixture(scope="module")
def distilled(module_file, tmp_path_factory):
    """A module student given its module by a relative path (the run keeps the absolute one)."""
    out = tmp_path_factory.mktemp("student") / "run"
    threads, here = torch.get_num_threads(), Path.cwd()
    try:
        os.chdir(module_file.parent)
        run = Distiller(student(module_file.name), out, progress=False)
        os.chdir(here)
        run.run()
    finally:
        os.chdir(here)
        torch.set_num_threads(threads)
    return out, run


def test_the_student_sees_the_modules_reading_of_the_frames_it_visited_never_the_block(distilled, module_file):
    """Replaying a stored teacher episode's actions in a pixel world seeded as the run's envs: the stored percept
    is the module's estimate from each rendered frame, not the simulator's block position."""
    out, run = distilled
    module = load_perception(module_file)
    assert specs.IMAGE not in run.obs_spec.shapes() and run.obs_spec.percept_dim == 3
    assert run.policy.cfg.actor == "recurrent-percept" and not run.policy.actor.reads_image
    ep0, ep1 = run.data.episode(0), run.data.episode(1)  # iteration 0: beta 1, the teacher drove both envs
    pool = EnvPool(run.cfg.env.replace(obs_mode="pixels"), 2, dagger_mod._derive_seeds(run.cfg.seed)["envs"])
    try:
        obs, _ = pool.reset()
        for t in range(len(ep0["action"]) + 1):
            grip = obs[specs.PROPRIO][:, slice(*specs.PROPRIO_LAYOUT["grip_pos"])]
            want = module.estimate(obs[specs.IMAGE], grip)
            got = np.stack([ep0["obs"][specs.PERCEPT][t], ep1["obs"][specs.PERCEPT][t]])
            np.testing.assert_allclose(got, want, atol=1e-6)
            np.testing.assert_allclose(np.stack([ep0["obs"][specs.STATE][t], ep1["obs"][specs.STATE][t]]),
                                       obs[specs.STATE], atol=1e-6)  # the same world, step for step
            if t < len(ep0["action"]):
                obs = pool.step(np.stack([ep0["action"][t], ep1["action"][t]]))[0]
    finally:
        pool.close()
    block = specs.block_position(ep0["obs"][specs.ACHIEVED_GOAL], ep0["obs"][specs.STATE])
    assert np.abs(ep0["obs"][specs.PERCEPT] - block).max() > 1e-2  # the module's error, not the true block
    # the percept normaliser learnt the module's estimates (all of them, the first observations included)
    stored = np.concatenate([run.data.episode(i)["obs"][specs.PERCEPT] for i in range(run.data.num_episodes)])
    norm = run.policy.percept_norm
    assert float(norm.count) == len(stored)
    np.testing.assert_allclose(norm.mean.numpy(), stored.astype(np.float64).mean(0), rtol=1e-6)


def test_a_module_student_evaluates_and_exports_as_the_composed_pixel_policy(distilled, module_file, tmp_path):
    out, _ = distilled
    saved = json.loads((out / "config.json").read_text())
    assert saved["distill"]["percept_module"] == saved["config"]["percept_module"] == str(module_file.resolve())
    assert saved["percept_module_sha256"] == file_sha256(module_file)
    agent, cfg, _ = load_agent(out)
    assert cfg.agent.actor == "recurrent-percept" and cfg.percept_module == str(module_file.resolve())
    assert cli_main(["export", str(out), "--out", str(tmp_path / "policy.pt")]) == 0
    assert Policy.load(tmp_path / "policy.pt").meta.actor == "modular"
    # what is evaluated is what would run: the run and its exported file give the same episodes
    for name, what in (("run", out), ("file", tmp_path / "policy.pt")):
        assert eval_main([str(what), "--splits", "train", "--episodes", "2", "--seed", "3",
                          "--out", str(tmp_path / name)]) == 0
    run_eval, file_eval = (json.loads((tmp_path / n / "eval.json").read_text())["runs"] for n in ("run", "file"))
    (a,), (b,) = run_eval.values(), file_eval.values()
    assert a["splits"]["train"]["mean_final_distance"] == pytest.approx(b["splits"]["train"]["mean_final_distance"],
                                                                        abs=1e-5)


def test_a_module_student_ships_with_a_card_that_says_its_controller_was_distilled(distilled, tmp_path):
    out, run = distilled
    card = load_eval_script("ship_policy").main([str(out), "--name", "push-mstudent", "--episodes", "1",
                                                 "--splits", "train", "--out-dir", str(tmp_path)])
    assert card["route"] == "distillation" and card["updates"] == run.updates == 10
    text = (tmp_path / "push-mstudent.md").read_text()
    assert "composed from a perception module and a controller" in text
    assert "recurrent-percept actor distilled with DAgger from the expert teacher (2 iterations" in text
    assert "asymmetric learner" not in text and "on this module's own estimates" in text


def test_rl_fine_tuning_from_a_module_student_needs_its_module(distilled, module_file, tmp_path):
    """train --init-actor STUDENT: the actor learnt on the module's estimates, so the run must read them too."""
    from robo_asym.config import load_preset
    from robo_asym.train.loop import Trainer

    out, _ = distilled
    cfg = load_preset("debug")
    cfg = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, actor="recurrent-percept"),
                              env=cfg.env.replace(task="push", obs_mode="percept", image_size=SIZE),
                              total_steps=100, warmup_steps=50, eval_every=0, torch_threads=1, init_actor=str(out))
    other = changed_module(module_file, tmp_path / "other.pt")
    for module, match in (("", "give this run that same file"), (str(other), f"{other} is another file")):
        with pytest.raises(ValueError, match=match):
            Trainer(dataclasses.replace(cfg, percept_module=module), tmp_path / "refused", progress=False)
        assert not (tmp_path / "refused").exists()
    tuned = Trainer(dataclasses.replace(cfg, percept_module=str(module_file)), tmp_path / "tuned", progress=False)
    agent, scfg, _ = load_agent(out)
    student = agent.policy.actor_weights(scfg.eval_weights).state_dict()
    for key, value in tuned.agent.actor.state_dict().items():
        assert torch.equal(value, student[key]), key
    tuned._close()


def test_a_changed_module_file_is_refused_by_resume_eval_and_export(module_file, tmp_path, capsys):
    mine = tmp_path / "module.pt"
    shutil.copy(module_file, mine)
    out = tmp_path / "run"
    Distiller(student(mine, iterations=1), out, progress=False).run()
    changed_module(module_file, mine)
    with pytest.raises(ValueError, match="not the file this run trained with"):
        Distiller(None, out, resume=True, progress=False)
    assert cli_main(["export", str(out), "--out", str(tmp_path / "policy.pt")]) != 0
    assert eval_main([str(out), "--splits", "train", "--episodes", "1", "--out", str(tmp_path / "ev")]) == 2
    assert capsys.readouterr().err.count("not the file this run trained with") == 2
    assert not (tmp_path / "policy.pt").exists() and not (tmp_path / "ev").exists()


def test_what_a_module_student_cannot_be_is_refused_before_anything_is_built(module_file, tmp_path, no_env, capsys):
    base = student(module_file)
    for changes, match in (
            ({"percept_module": ""}, "reads obs\\['percept'\\], the simulator's own block position, which no robot "
                                     "has; give percept_module"),
            ({"agent": dataclasses.replace(base.agent, actor="recurrent")},
             "actor 'recurrent' reads none; use actor recurrent-percept"),
            ({"init_encoder": str(module_file)}, "init_encoder is for a pixel student's CNN"),
            ({"env": base.env.replace(percept_noise_cm=2.0)}, "drop the synthetic ones"),
            ({"env": base.env.replace(task="peek_push")}, "task 'peek_push' has a percept of 6")):
        with pytest.raises(ValueError, match=match):
            dataclasses.replace(base, **changes)
    with pytest.raises(ValueError, match="freeze_encoder keeps a pixel actor's CNN fixed, and actor "
                                         "'recurrent-percept' has none"):
        dataclasses.replace(base, agent=dataclasses.replace(base.agent, freeze_encoder=True))
    with pytest.raises(ValueError, match="image_size 48 vs 32"):
        Distiller(dataclasses.replace(base, env=base.env.replace(image_size=48)), tmp_path / "wide", progress=False)
    with pytest.raises(ValueError, match="no such file"):
        Distiller(dataclasses.replace(base, percept_module=str(tmp_path / "nowhere.pt")), tmp_path / "nowhere",
                  progress=False)
    assert not (tmp_path / "wide").exists() and not (tmp_path / "nowhere").exists()
    capsys.readouterr()
    for argv in (["--preset", "debug", "--task", "push", "--actor", "recurrent-percept"], ["--preset", "push-percept"]):
        assert cli_main(["distill", "--teacher", "expert", *argv, "--out", str(tmp_path / "cli")]) == 2
        assert "give percept_module (--percept-module" in capsys.readouterr().err and not (tmp_path / "cli").exists()
    # a percept preset with its module is a module student (the preset's world and controller), however spelt
    for given in (["--percept-module", str(module_file)], [f"--percept-module={module_file}"],
                  ["--percept_module", str(module_file)]):
        cfg, _ = parse(["--teacher", "expert", "--preset", "pick-percept", *given, "--out", str(tmp_path / "p")])
        assert (cfg.task, cfg.agent.actor, cfg.env.obs_mode, cfg.percept_module, cfg.batch_size) == \
            ("pick_and_place", "recurrent-percept", "percept", str(module_file), 64)
    # and so is any preset's, or none, with the actor and the module given as flags
    for preset in ([], ["--preset", "debug"]):
        cfg, _ = parse(["--teacher", "expert", *preset, "--task", "push", "--actor", "recurrent-percept",
                        "--percept-module", str(module_file), "--out", str(tmp_path / "p")])
        assert (cfg.agent.actor, cfg.env.obs_mode, cfg.percept_module) == ("recurrent-percept", "percept",
                                                                           str(module_file))
    with pytest.raises(SystemExit) as shown:  # a percept preset's help shows, without a module
        parse(["--preset", "push-percept", "--help"])
    assert shown.value.code == 0 and "--percept-module" in capsys.readouterr().out
