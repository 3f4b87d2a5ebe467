"""A controller trained on a frozen perception module's estimates (TrainConfig.percept_module): the envs render
the camera, the module reads it, and the percept actor learns, is evaluated and is exported with that reading."""

import dataclasses
import json

import numpy as np
import pytest
from eval_scripts import changed_module, few_update_module, load_eval_script

import robo_asym
from robo_asym import specs
from robo_asym.config import load_preset
from robo_asym.deploy import Policy
from robo_asym.deploy.export import compose_policy, export_policy, load_agent, load_perception
from robo_asym.evaluation import AgentPolicy
from robo_asym.evaluation.cli import eval_main
from robo_asym.io import file_sha256
from robo_asym.train.collect import EnvPool, ModulePerceptPool
from robo_asym.train.loop import Trainer

SIZE = 32


@pytest.fixture(scope="module")
def module_file(tmp_path_factory):
    """A few-update probe with the gripper read-out (push, 32 px): a poor reader, far from the true block."""
    return few_update_module(tmp_path_factory.mktemp("module"), size=SIZE)


def _config(module_file, env=None, **change):
    """A seconds-long percept push run on ``module_file``'s estimates (``env``: EnvConfig fields to change)."""
    cfg = load_preset("debug")
    world = {"task": "push", "obs_mode": "percept", "image_size": SIZE, **(env or {})}
    run = {"total_steps": 100, "warmup_steps": 50, "eval_every": 100, "eval_episodes": 1, "torch_threads": 1, **change}
    return dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, actor="recurrent-percept"),
                               env=cfg.env.replace(**world), percept_module=str(module_file), **run)


@pytest.fixture(scope="module")
def trained(module_file, tmp_path_factory):
    """A run on the module's estimates, recording an episode to rerun each training episode: (run dir, trainer)."""
    out = tmp_path_factory.mktemp("run") / "run"
    trainer = Trainer(_config(module_file, rerun_every=1), out, progress=False)
    trainer.run()
    return out, trainer


@pytest.fixture(scope="module")
def run(trained):
    return trained[0]


def test_the_actors_percept_is_the_modules_reading_of_the_rendered_image(module_file):
    module = load_perception(module_file)
    cfg = _config(module_file)
    pool, pixels, truth = (ModulePerceptPool(cfg.env, 1, 3, module), EnvPool(cfg.env.replace(obs_mode="pixels"), 1, 3),
                           EnvPool(cfg.env, 1, 3))
    try:
        assert specs.IMAGE not in pool.obs_spec.shapes() and specs.PERCEPT in pool.obs_spec.shapes()
        obs, seen, true = pool.reset()[0], pixels.reset()[0], truth.reset()[0]
        action = np.full((1, 4), 0.5, np.float32)
        for _ in range(2):
            grip = seen[specs.PROPRIO][:, slice(*specs.PROPRIO_LAYOUT["grip_pos"])]
            np.testing.assert_array_equal(obs[specs.PERCEPT], module.estimate(seen[specs.IMAGE], grip))
            # the simulator's percept (the block where it is) is not what the actor gets
            assert np.abs(obs[specs.PERCEPT] - true[specs.PERCEPT]).max() > 1e-3
            np.testing.assert_array_equal(obs[specs.STATE], true[specs.STATE])  # the critic's state stays true
            obs, seen, true = pool.step(action)[0], pixels.step(action)[0], truth.step(action)[0]
    finally:
        for p in (pool, pixels, truth):
            p.close()


def test_a_module_run_learns_evaluates_and_records_on_the_modules_estimates(trained, module_file):
    from robo_asym.evaluation.core import ModulePerceptPolicy
    from robo_asym.train.loop import eval_setup

    out, trainer = trained
    replay = trainer.replay.state_dict()
    percept, block = replay[f"obs.{specs.PERCEPT}"], replay[f"obs.{specs.ACHIEVED_GOAL}"]  # push: the block
    assert len(percept) == 2 and f"obs.{specs.IMAGE}" not in replay
    # what the actor learnt from is the module's (poor) reading, not the block where it was
    assert np.linalg.norm(percept - block, axis=-1).mean() > 0.02
    policy, env = eval_setup(trainer.agent, trainer.cfg, "val", perception=trainer.perception)
    assert isinstance(policy, ModulePerceptPolicy) and env.obs_mode == "pixels" and env.split_name == "val"
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert any("eval/train/success_rate" in r for r in rows)
    assert len(list((out / "recordings").glob("*.rrd"))) == 2  # with the critic's values over the module's reading


def test_a_module_run_is_evaluated_and_exported_as_the_composed_pixel_policy(run, module_file, tmp_path):
    saved = json.loads((run / "config.json").read_text())
    assert saved["config"]["percept_module"] == str(module_file)
    assert saved["percept_module_sha256"] == file_sha256(module_file)
    assert saved["obs_spec"]["image_shape"] is None and saved["obs_spec"]["percept_dim"] == 3  # no image replayed
    exported = export_policy(run, tmp_path / "policy.pt")
    meta = Policy.load(exported).meta
    assert meta.actor == "modular" and meta.env["obs_mode"] == "pixels"
    # robo-asym eval of the run acts as the exported pixel policy does: on the module's reading of each frame
    assert eval_main([str(run), "--splits", "train", "--episodes", "2", "--num-envs", "2", "--rerun",
                      str(tmp_path / "eval.rrd"), "--out", str(tmp_path / "eval")]) == 0
    assert (tmp_path / "eval.rrd").stat().st_size > 0
    from robo_asym.evaluation.cli import _policy, build_parser, validate

    args = build_parser().parse_args([str(run), "--splits", "train", "--out", str(tmp_path / "x")])
    (entry,) = validate(args).entries
    agent, cfg, _ = load_agent(run)
    deployed, evaluated, perfect = Policy.load(exported), _policy(entry), AgentPolicy(agent, cfg.eval_weights)
    pixels, truth = robo_asym.make(entry.env), robo_asym.make(cfg.env)
    try:
        (obs, _), (true, _) = pixels.reset(seed=5), truth.reset(seed=5)
        evaluated.reset(1)
        perfect.reset(1)
        first = np.ones(1, bool)
        for _ in range(4):
            a = evaluated.act({k: v[None] for k, v in obs.items()}, first)[0]
            b = deployed.act(obs[specs.IMAGE], obs[specs.PROPRIO], obs[specs.DESIRED_GOAL], color="rgb")
            c = perfect.act({k: v[None] for k, v in true.items()}, first)[0]
            np.testing.assert_allclose(a, b, atol=1e-5)
            assert np.abs(a - c).max() > 1e-4  # not the same controller on the simulator's percept
            first[:] = False
            obs, true = pixels.step(a)[0], truth.step(a)[0]
    finally:
        pixels.close()
        truth.close()


def test_what_a_module_run_cannot_be_is_refused_before_anything_is_written(module_file, tmp_path):
    for change, match in (({"env": {"percept_bias_cm": 2.0}}, "drop the synthetic ones"),
                          ({"env": {"flicker": 0.5}}, "set flicker 0"),
                          ({"collector": "ray"}, "use collector local"),
                          ({"env": {"task": "peek_push"}}, "task 'peek_push' has a percept of 6")):
        with pytest.raises(ValueError, match=match):
            _config(module_file, **change)
    with pytest.raises(ValueError, match="actor 'recurrent' reads none; use actor recurrent-percept"):
        dataclasses.replace(load_preset("debug"), percept_module=str(module_file))
    with pytest.raises(ValueError, match="image_size 48 vs 32"):
        Trainer(_config(module_file, env={"image_size": 48}), tmp_path / "wide", progress=False)
    with pytest.raises(ValueError, match="image_kind 'depth' vs 'rgb'"):  # a colour module cannot read depth
        Trainer(_config(module_file, env={"image_kind": "depth"}), tmp_path / "wide", progress=False)
    with pytest.raises(ValueError, match="no such file"):
        Trainer(_config(tmp_path / "nowhere.pt"), tmp_path / "nowhere", progress=False)
    assert not (tmp_path / "wide").exists() and not (tmp_path / "nowhere").exists()


def test_a_changed_module_file_is_refused_by_resume_eval_and_export(module_file, tmp_path, capsys):
    import shutil

    mine = tmp_path / "module.pt"
    shutil.copy(module_file, mine)
    out = tmp_path / "run"
    Trainer(_config(mine, eval_every=0), out, progress=False).run()
    changed_module(module_file, mine)
    with pytest.raises(ValueError, match="not the file this run trained with"):
        export_policy(out, tmp_path / "policy.pt")
    with pytest.raises(ValueError, match="not the file this run trained with"):
        Trainer(None, out, resume=True, total_steps=200, progress=False)
    assert eval_main([str(out), "--splits", "train", "--episodes", "1", "--out", str(tmp_path / "ev")]) == 2
    assert "not the file this run trained with" in capsys.readouterr().err
    with pytest.raises(ValueError, match="trained on the estimates of .* export it without --perception"):
        compose_policy(module_file, out, tmp_path / "policy.pt")  # another module than the one it trained on
    assert not (tmp_path / "policy.pt").exists() and not (tmp_path / "ev").exists()


def test_a_module_run_ships_composed_with_its_module_and_a_card_that_says_how_it_trained(run, module_file, tmp_path):
    ship = load_eval_script("ship_policy")
    card = ship.main([str(run), "--name", "looped", "--episodes", "1", "--splits", "train", "--out-dir",
                      str(tmp_path)])
    assert Policy.load(tmp_path / "looped.pt").meta.actor == "modular"
    assert card["perception"]["file"] == str(module_file) and card["config"]["percept_module"] == str(module_file)
    text = (tmp_path / "looped.md").read_text()
    assert "on this module's own estimates" in text and "offset of" not in text and "--perception" not in text
    with pytest.raises(SystemExit, match="drop --perception"):
        ship.main([str(run), "--name", "other", "--out-dir", str(tmp_path), "--perception", str(module_file)])
    assert not (tmp_path / "other.pt").exists()


def test_a_controller_trains_on_a_keypoint_modules_estimates_and_exports_with_it(tmp_path):
    """--percept-module with the keypoint read-out (the block found in the image, placed on the table): the actor
    learns from those estimates, and the run exports as the composed policy that acts on them."""
    load_eval_script("perception_probe").main([
        "--task", "push", "--image-size", str(SIZE), "--frames", "12", "--test-frames", "6", "--updates", "3",
        "--batch", "4", "--test-splits", "train", "--torch-threads", "1", "--encoder-channels", "8",
        "--feature-dim", "16", "--readout", "keypoint", "--json", str(tmp_path / "probe.json"),
        "--save-encoder", str(tmp_path / "encoder.pt")])
    module_file = tmp_path / "encoder.pt"
    rest_z = json.loads((tmp_path / "probe.json").read_text())["rest_z"]
    trainer = Trainer(_config(module_file, eval_every=0), tmp_path / "run", progress=False)
    trainer.run()
    percept = trainer.replay.state_dict()[f"obs.{specs.PERCEPT}"]
    np.testing.assert_allclose(percept[..., 2], rest_z, atol=1e-5)  # on the table, where the module places it
    exported = Policy.load(export_policy(tmp_path / "run", tmp_path / "policy.pt"))
    assert exported.meta.actor == "modular"
    env = robo_asym.make(exported.meta.env["task"], image_size=SIZE, randomization="train")
    obs, _ = env.reset(seed=0)
    assert np.isfinite(exported.act(obs[specs.IMAGE], obs[specs.PROPRIO], obs[specs.DESIRED_GOAL], color="rgb")).all()
    env.close()
