"""A pixel policy composed from a perception module and a percept controller: robo-asym export RUN --perception
ENCODER.pt (robo_asym.deploy.export.compose_policy, robo_asym.networks.actors.ModularPixelActor)."""

import dataclasses
import json

import numpy as np
import pytest
import torch
from eval_scripts import few_update_module, load_eval_script

from robo_asym.config import load_preset
from robo_asym.deploy import Policy
from robo_asym.deploy.export import compose_policy, export_policy, load_agent, perception_from_policy
from robo_asym.train.loop import Trainer

SIZE = 32


def _probe_module():
    return load_eval_script("perception_probe")


def _probe(out, *extra):
    """A few-update probe with the gripper read-out (push, 32 px), saved as ``out``/encoder.pt."""
    return few_update_module(out, *extra, size=SIZE)


@pytest.fixture(scope="module")
def parts(tmp_path_factory):
    """A few-update probe with the gripper read-out (push, 32 px) and a short percept push run."""
    out = tmp_path_factory.mktemp("compose")
    return _probe(out), _percept_run(out / "controller", seed=0)


@pytest.mark.parametrize("target", ["block", "block-gripper"])
def test_the_composed_policy_is_the_controller_acting_on_the_modules_estimate(parts, target, tmp_path):
    encoder_file, controller = parts
    relative = target == "block-gripper"  # the module reads the block's offset from the gripper
    if relative:
        encoder_file = _probe(tmp_path, "--target", target)
    path = compose_policy(encoder_file, controller, tmp_path / "policy.pt")
    policy = Policy.load(path)
    assert policy.meta.actor == "modular" and policy.meta.image_size == SIZE
    env = policy.meta.env
    assert env["obs_mode"] == "pixels" and env.get("percept_bias_cm", 0) == 0 and env.get("percept_noise_cm", 0) == 0
    saved = torch.load(encoder_file, weights_only=True)
    ro = saved["readout"]
    agent, cfg, _ = load_agent(controller)
    pol = agent.policy
    # the module's estimate, computed here from the file alone, with the gripper's world position as it is
    from robo_asym.networks.encoders import ConvEncoder, mlp

    arch = saved["arch"]
    encoder = ConvEncoder(tuple(arch["image_shape"]), arch["channels"], arch["strides"], arch["feature_dim"],
                          arch["head"])
    encoder.load_state_dict(saved["state_dict"])
    readout = mlp(encoder.feature_dim + 3, ro["hidden"], 3)
    readout.load_state_dict(ro["state_dict"])
    rng = np.random.default_rng(0)
    module = torch.jit.load(str(path))
    actor = pol.actor_weights(cfg.eval_weights)
    hidden_a = tuple(torch.zeros(1, *shape) for shape, _ in policy.meta.hidden)
    hidden_b = actor.initial_hidden(1)
    prev = torch.zeros(1, 4)
    for step in range(3):
        image = torch.from_numpy(rng.integers(0, 256, (1, SIZE, SIZE, 3), dtype=np.uint8))
        proprio = torch.from_numpy(rng.normal(0, 0.1, (1, 10)).astype(np.float32))
        proprio[0, :3] += torch.tensor([1.3, 0.75, 0.45])
        goal = torch.tensor([[1.3, 0.8, 0.42]])
        first = torch.tensor([step == 0])
        with torch.no_grad():
            z = encoder(image.unsqueeze(1))
            grip = (proprio[:, :3] - torch.tensor(ro["grip_mean"])) / torch.tensor(ro["grip_std"])
            estimate = readout(torch.cat([z, grip.unsqueeze(1)], -1)) * torch.tensor(ro["std"])
            estimate = estimate + torch.tensor(ro["mean"]) + (proprio[:, :3].unsqueeze(1) if relative else 0)
            want = actor(pol.percept_norm(estimate), pol.proprio_norm(proprio).unsqueeze(1),
                         pol.goal_norm(goal).unsqueeze(1), prev.unsqueeze(1), hidden_b, first.unsqueeze(1))
            got, hidden_a = module(image, proprio, goal, prev, hidden_a, first)
        torch.testing.assert_close(got, want.action.squeeze(1), rtol=0, atol=1e-5)
        hidden_b, prev = want.hidden, got
    action = policy.act(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), np.zeros(10, np.float32),
                        np.zeros(3, np.float32))
    assert action.shape == (4,) and np.isfinite(action).all()
    # the module as a controller trained on its estimates sees it (--percept-module): the same addition
    from robo_asym.deploy.export import load_perception

    module_parts = load_perception(encoder_file)
    frames = rng.integers(0, 256, (5, SIZE, SIZE, 3), dtype=np.uint8)
    grip = np.array([1.3, 0.75, 0.45], np.float32) + rng.normal(0, 0.1, (5, 3)).astype(np.float32)
    offset = module_parts.estimate(frames, grip) - dataclasses.replace(module_parts, relative=False).estimate(
        frames, grip)
    assert module_parts.relative is relative
    np.testing.assert_allclose(offset, grip if relative else 0 * grip, rtol=0, atol=1e-5)
    # read back from the policy file, the module still adds the gripper back (or does not)
    assert perception_from_policy(path).relative is relative
    torch.testing.assert_close(_act(compose_policy(path, controller, tmp_path / "again.pt")), _act(path),
                               rtol=0, atol=1e-6)


def test_the_composed_policy_sees_through_the_camera_its_module_was_trained_on(parts, tmp_path):
    encoder_file, controller = parts
    saved = torch.load(encoder_file, weights_only=True)
    saved["meta"] = {**saved["meta"], "camera": "side", "camera_fovy": 40.0}
    torch.save(saved, tmp_path / "side.pt")
    env = Policy.load(compose_policy(tmp_path / "side.pt", controller, tmp_path / "policy.pt")).meta.env
    assert (env["camera"], env["camera_fovy"], env["image_size"]) == ("side", 40.0, SIZE)


def test_a_depth_module_composes_into_a_policy_that_reads_and_is_evaluated_through_depth(parts, tmp_path):
    from robo_asym.evaluation.cli import eval_main

    encoder_file, controller = parts
    assert Policy.load(compose_policy(encoder_file, controller, tmp_path / "rgb.pt")).image_kind == "rgb"
    depth = _probe(tmp_path, "--image-kind", "depth")
    assert json.loads((tmp_path / "probe.json").read_text())["image_kind"] == "depth"
    path = compose_policy(depth, controller, tmp_path / "policy.pt")
    policy = Policy.load(path)
    assert policy.image_kind == "depth" and policy.meta.env["image_kind"] == "depth"
    # its own format (a version without depth cameras refuses it), nearest resizing, and the encoding it reads
    from robo_asym.deploy.policy import DEPTH_FORMAT
    from robo_asym.specs import depth_encoding

    assert (policy.meta.format, policy.meta.resize_interpolation) == (DEPTH_FORMAT, "nearest")
    assert policy.meta.depth == depth_encoding("front")
    assert Policy.load(tmp_path / "rgb.pt").meta.format == "robo_asym.policy/1"
    assert perception_from_policy(path).view["image_kind"] == "depth"  # kept when the module is reused
    # evaluated in a depth env, through the policy's depth path (which refuses what is not a depth image)
    assert eval_main([str(path), "--splits", "train", "--episodes", "1", "--out", str(tmp_path / "eval")]) == 0
    assert json.loads((tmp_path / "eval" / "eval.json").read_text())["env"]["train"]["image_kind"] == "depth"


def test_the_composed_policy_evaluates_like_an_exported_one(parts, tmp_path):
    from robo_asym.evaluation.cli import eval_main

    path = compose_policy(*parts, tmp_path / "policy.pt")
    out = tmp_path / "eval"
    assert eval_main([str(path), "--splits", "train", "--episodes", "2", "--out", str(out)]) == 0
    rows = json.loads((out / "eval.json").read_text())
    assert "policy.pt" in json.dumps(rows) and (out / "eval.md").exists()


def test_what_cannot_be_composed_is_refused_before_anything_is_written(parts, tmp_path):
    encoder_file, controller = parts
    saved = torch.load(encoder_file, weights_only=True)
    out = tmp_path / "policy.pt"

    def variant(name, change):
        d = {**saved, "readout": dict(saved["readout"]), "meta": dict(saved["meta"])}
        change(d)
        torch.save(d, tmp_path / name)
        return tmp_path / name

    with pytest.raises(ValueError, match="without its read-out"):
        compose_policy(variant("bare.pt", lambda d: d.pop("readout")), controller, out)
    with pytest.raises(ValueError, match="regresses 'gripper'; valid: \\['block', 'block-gripper'\\]"):
        compose_policy(variant("rel.pt", lambda d: d["readout"].update(target="gripper")), controller, out)
    valid = "\\['linear', 'mlp', 'mlp\\+gripper', 'keypoint'\\]"
    with pytest.raises(ValueError, match=f"unknown read-out 'cnn'; valid: {valid}"):
        compose_policy(variant("kind.pt", lambda d: d["readout"].update(kind="cnn")), controller, out)
    with pytest.raises(ValueError, match="damaged read-out .*missing \\['grip_std'\\]"):
        compose_policy(variant("nogrip.pt", lambda d: d["readout"].pop("grip_std")), controller, out)
    with pytest.raises(ValueError, match="reads 'pick_and_place' frames.*'push'"):
        compose_policy(variant("pick.pt", lambda d: d["meta"].update(task="pick_and_place")), controller, out)
    with pytest.raises(ValueError, match="must be a 'recurrent-percept' run"):
        reach = tmp_path / "reach"
        Trainer(dataclasses.replace(load_preset("debug"), total_steps=60, warmup_steps=30, eval_every=0,
                                    torch_threads=1), reach, progress=False).run()
        compose_policy(encoder_file, reach, out)
    exported = export_policy(reach, tmp_path / "reach.pt")  # a policy file, but not a composed one
    with pytest.raises(ValueError, match="a 'recurrent' policy; only a composed policy .*holds a perception module"):
        compose_policy(exported, controller, out)
    assert not out.exists()


def _percept_run(out, seed):
    """A short percept push run (the controller of a composed policy)."""
    cfg = load_preset("debug")
    cfg = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, actor="recurrent-percept"),
                              env=cfg.env.replace(task="push", obs_mode="percept", image_size=SIZE,
                                                  percept_bias_cm=1.0, percept_noise_cm=1.0),
                              total_steps=120, warmup_steps=60, eval_every=0, torch_threads=1, seed=seed)
    Trainer(cfg, out, progress=False).run()
    return out


def _act(path, steps=3, seed=1):
    """A policy file's actions over a few steps of seeded random inputs."""
    module, meta = torch.jit.load(str(path)), Policy.load(path).meta
    g = torch.Generator().manual_seed(seed)
    hidden, prev, out = tuple(torch.zeros(2, *shape) for shape, _ in meta.hidden), torch.zeros(2, 4), []
    for t in range(steps):
        image = torch.randint(0, 256, (2, SIZE, SIZE, 3), generator=g, dtype=torch.uint8)
        proprio = torch.tensor([1.3, 0.75, 0.45] + [0.0] * 7) + 0.1 * torch.randn(2, 10, generator=g)
        goal = torch.tensor([1.3, 0.8, 0.42]) + 0.05 * torch.randn(2, 3, generator=g)
        with torch.no_grad():
            prev, hidden = module(image, proprio, goal, prev, hidden, torch.full((2,), t == 0))
        out.append(prev)
    return torch.stack(out)


@pytest.mark.parametrize("head", ["flatten", "spatial-softmax"])
def test_a_composed_policys_module_is_reused_with_another_controller(parts, head, tmp_path):
    encoder_file, controller = parts
    if head != "flatten":  # a module of the other encoder head, from its own few-update probe
        encoder_file = tmp_path / "keypoints.pt"
        _probe_module().main(["--task", "push", "--image-size", str(SIZE), "--frames", "12", "--test-frames", "6",
                              "--updates", "3", "--batch", "4", "--test-splits", "train", "--torch-threads", "1",
                              "--encoder-channels", "8", "--feature-dim", "16", "--readout", "mlp+gripper",
                              "--encoder-head", "spatial-softmax", "--json", str(tmp_path / "probe.json"),
                              "--save-encoder", str(encoder_file)])
    saved = torch.load(encoder_file, weights_only=True)
    saved["meta"] = {**saved["meta"], "camera": "side", "camera_fovy": 40.0}
    torch.save(saved, tmp_path / "side.pt")
    first = compose_policy(tmp_path / "side.pt", controller, tmp_path / "first.pt")
    other = _percept_run(tmp_path / "other", seed=7)
    reused = compose_policy(first, other, tmp_path / "reused.pt")
    # the module read back from the policy file is the encoder file's: the same policy as composing from it
    direct = compose_policy(tmp_path / "side.pt", other, tmp_path / "direct.pt")
    torch.testing.assert_close(_act(reused), _act(direct), rtol=0, atol=1e-6)
    assert not torch.allclose(_act(reused), _act(first), atol=1e-3)  # and the other controller acts
    env = Policy.load(reused).meta.env
    assert (env["camera"], env["camera_fovy"], env["image_size"]) == ("side", 40.0, SIZE)
    parts_ = perception_from_policy(first)
    assert parts_.uses_gripper and parts_.encoder.head == head and parts_.task == "push"


def test_a_module_that_cannot_be_read_back_is_refused(parts, tmp_path, monkeypatch):
    from robo_asym.networks.encoders import ConvEncoder

    encoder_file, controller = parts
    first = compose_policy(encoder_file, controller, tmp_path / "first.pt")
    real = ConvEncoder.forward
    monkeypatch.setattr(ConvEncoder, "forward", lambda self, image: real(self, image) * 0.5)  # reads otherwise
    with pytest.raises(ValueError, match="could not be rebuilt into a module that reads images as the file does "
                                         "\\(largest difference"):
        compose_policy(first, controller, tmp_path / "never.pt")
    assert not (tmp_path / "never.pt").exists()


def test_a_composed_policy_ships_with_a_card_that_names_both_parts(parts, tmp_path):
    encoder_file, controller = parts
    ship = load_eval_script("ship_policy")
    card = ship.main([str(controller), "--name", "composed", "--episodes", "2", "--splits", "train",
                      "--out-dir", str(tmp_path), "--perception", str(encoder_file)])
    assert Policy.load(tmp_path / "composed.pt").meta.actor == "modular"
    assert card["perception"]["readout"] == "mlp+gripper" and card["perception"]["file"] == str(encoder_file)
    text = (tmp_path / "composed.md").read_text()
    assert "modular actor" in text and "mlp+gripper read-out" in text and "offset of 1 cm" in text
    assert "--perception ENCODER.pt" in text and "min training the perception module" in text
    assert "updates, shift augmentation, seed" in " ".join(text.split())
    # the card says how the module's images were varied
    (tmp_path / "jitter").mkdir()
    jittered = _probe(tmp_path / "jitter", "--colour-jitter", "0.3", "--rotate-deg", "2")
    ship.main([str(controller), "--name", "jitter", "--episodes", "1", "--splits", "train", "--out-dir", str(tmp_path),
               "--perception", str(jittered)])
    assert "shift augmentation with rotation 2 deg, colour jitter 0.3, seed" in \
        " ".join((tmp_path / "jitter.md").read_text().split())
    with pytest.raises(SystemExit):
        ship.main([str(controller), "--name", "x", "--out-dir", str(tmp_path), "--perception", "missing.pt"])
    # the module of the shipped policy, reused: the new card carries the old card's module facts
    again = ship.main([str(controller), "--name", "again", "--episodes", "2", "--splits", "train",
                       "--out-dir", str(tmp_path), "--perception", str(tmp_path / "composed.pt")])
    assert again["perception"]["file"] == str(encoder_file)
    assert again["perception"]["read_back_from"] == str(tmp_path / "composed.pt")
    assert "read back from the composed policy" in (tmp_path / "again.md").read_text()
    (tmp_path / "again.json").unlink()  # a composed policy without its card: refused, nothing written
    with pytest.raises(SystemExit):
        ship.main([str(controller), "--name", "x", "--out-dir", str(tmp_path), "--perception",
                   str(tmp_path / "again.pt")])
    assert not (tmp_path / "x.pt").exists()


def test_module_on_policy_measures_the_module_along_the_policys_own_episodes(parts, tmp_path):
    script = load_eval_script("module_on_policy")
    path = compose_policy(*parts, tmp_path / "policy.pt")
    out = tmp_path / "m.json"
    report = script.main([str(path), "--splits", "train", "--episodes", "2", "--json", str(out)])
    row = report["policies"][str(path)]["train"]
    frames = sum(row[ph]["all"]["frames"] for ph in script.PHASES)
    assert frames == 2 * 50 and json.loads(out.read_text())["policies"][str(path)]["train"] == row  # every step
    assert sum(row[ph]["succeeded"]["frames"] + row[ph]["failed"]["frames"] for ph in script.PHASES) == frames
    assert row["far"]["all"]["mean_cm"] > 0  # a few-update module misreads the block
    far = row["far"]["all"]  # the block is more than 5 cm from the gripper in every far frame
    assert far["true_to_gripper_cm"] > 5 and far["to_gripper_cm"] != far["true_to_gripper_cm"]
    # the same episodes, the same errors
    again = script.main([str(path), "--splits", "train", "--episodes", "2", "--json", str(tmp_path / "n.json")])
    assert again["policies"][str(path)]["train"] == row
    rest = 0.42
    assert script.phase_of(np.array([1.3, 0.75, rest + 0.03]), np.array([1.3, 0.75, 0.6]), rest) == "lifted"
    assert script.phase_of(np.array([1.3, 0.75, rest]), np.array([1.3, 0.79, rest]), rest) == "near"
    assert script.phase_of(np.array([1.3, 0.75, rest]), np.array([1.3, 0.85, rest]), rest) == "far"
    with pytest.raises(SystemExit):
        script.main([str(tmp_path / "nowhere.pt")])


def test_the_probe_adds_frames_of_episodes_a_policy_drives(parts, tmp_path, capsys):
    path = compose_policy(*parts, tmp_path / "policy.pt")
    probe = _probe_module()
    cache = tmp_path / "cache"
    env = probe.EnvConfig(task="push", image_size=SIZE)
    images, targets = probe.collect(env, 10, seed=3, cache=cache, policy=str(path))
    assert images.shape == (10, SIZE, SIZE, 3) and len(list(cache.glob("*_policy-*"))) == 1
    expert, _ = probe.collect(env, 10, seed=3, driver="expert")
    np.testing.assert_array_equal(images[0], expert[0])  # the same first frame (step 0), then the policy drives
    assert np.abs(targets[1:, 3:] - _[1:, 3:]).max() > 1e-3  # the gripper goes where the policy takes it
    encoder = _probe(tmp_path, "--mix-policy", str(path), "--mix-frames", "5")
    report = json.loads((tmp_path / "probe.json").read_text())
    assert (report["mix_policy"], report["mix_frames"]) == (str(path), 5)
    assert torch.load(encoder, weights_only=True)["meta"]["mix_frames"] == 5
    for bad, match in ((["--mix-policy", str(path)], "go together"),
                       (["--mix-policy", str(path), "--mix-frames", "5", "--image-kind", "depth"],
                        "image_kind 'depth' vs 'rgb'")):
        with pytest.raises(SystemExit):
            _probe(tmp_path / "bad", *bad)
        assert match in capsys.readouterr().err


def test_extra_frames_add_episodes_of_their_own_and_keep_the_first_sets_render(parts, tmp_path, capsys):
    """--extra-frames N: N more frames of the driver's episodes from other env seeds, cached apart, so a larger
    training set reuses the cached render of a smaller one; the card counts them all."""
    cache = tmp_path / "cache"
    _probe(tmp_path / "small", "--cache", str(cache))
    before = set(cache.iterdir())  # the training frames (seed 0) and the test frames
    (first,) = cache.glob("*_12_0.npz")
    encoder = _probe(tmp_path / "big", "--cache", str(cache), "--extra-frames", "6")
    (extra,) = set(cache.iterdir()) - before  # only the extra frames are rendered
    with np.load(first) as a, np.load(extra) as b:
        assert len(a["images"]) == 12 and len(b["images"]) == 6
        assert not any((b["images"] == frame).all(axis=(1, 2, 3)).any() for frame in a["images"])  # other episodes
    report = json.loads((tmp_path / "big" / "probe.json").read_text())
    assert (report["frames"], report["extra_frames"], report["train_frames"]) == (12, 6, 18)
    meta = torch.load(encoder, weights_only=True)["meta"]
    assert (meta["frames"], meta["extra_frames"]) == (12, 6)
    load_eval_script("ship_policy").main([str(parts[1]), "--name", "big", "--episodes", "1", "--splits", "train",
                                          "--out-dir", str(tmp_path), "--perception", str(encoder)])
    assert "on 18 random-driven frames of train" in " ".join((tmp_path / "big.md").read_text().split())
    with pytest.raises(SystemExit):
        _probe(tmp_path / "bad", "--extra-frames", "-1")
    assert "--extra-frames must be >= 0, got -1" in capsys.readouterr().err


def test_a_keypoint_module_composes_into_a_policy_that_acts_on_the_block_it_places(parts, tmp_path):
    """--readout keypoint --save-encoder: the composed policy is the controller acting on the block that the
    module finds in the image and places through its calibration (the same as load_perception's estimate, which a
    controller trained on its estimates reads); the policy file hands the module back, for another controller and for
    eval/module_on_policy.py."""
    from robo_asym.deploy.export import load_perception
    from robo_asym.networks.keypoints import KeypointReadout

    _, controller = parts
    encoder_file = _probe(tmp_path, "--readout", "keypoint")
    report = json.loads((tmp_path / "probe.json").read_text())
    assert report["readout"] == "keypoint" and report["nominal_camera"]["size"] == SIZE
    module_parts = load_perception(encoder_file)
    assert isinstance(module_parts.readout, KeypointReadout)
    assert float(module_parts.readout.rest_z) == pytest.approx(report["rest_z"])
    path = compose_policy(encoder_file, controller, tmp_path / "policy.pt")
    agent, cfg, _ = load_agent(controller)
    pol, actor = agent.policy, agent.policy.actor_weights(cfg.eval_weights)
    module = torch.jit.load(str(path))
    rng = np.random.default_rng(0)
    hidden_a, hidden_b = tuple(torch.zeros(1, *s) for s, _ in Policy.load(path).meta.hidden), actor.initial_hidden(1)
    prev = torch.zeros(1, 4)
    for step in range(3):
        image = rng.integers(0, 256, (1, SIZE, SIZE, 3), dtype=np.uint8)
        proprio = np.concatenate([[1.3, 0.75, 0.45] + rng.normal(0, 0.05, 3), rng.normal(0, 0.1, 7)])[None]
        proprio = torch.from_numpy(proprio.astype(np.float32))
        goal, first = torch.tensor([[1.3, 0.8, 0.42]]), torch.tensor([step == 0])
        estimate = torch.from_numpy(module_parts.estimate(image, proprio[:, :3].numpy())).unsqueeze(1)
        with torch.no_grad():
            want = actor(pol.percept_norm(estimate), pol.proprio_norm(proprio).unsqueeze(1),
                         pol.goal_norm(goal).unsqueeze(1), prev.unsqueeze(1), hidden_b, first.unsqueeze(1))
            got, hidden_a = module(torch.from_numpy(image), proprio, goal, prev, hidden_a, first)
        torch.testing.assert_close(got, want.action.squeeze(1), rtol=0, atol=1e-5)
        hidden_b, prev = want.hidden, got
    # the estimate is the read-out's pixels placed on the table: at the resting height, where the pixels' rays meet
    frames = rng.integers(0, 256, (4, SIZE, SIZE, 3), dtype=np.uint8)
    grip = np.array([[1.3, 0.75, 0.45]] * 4, np.float32)
    assert np.allclose(module_parts.estimate(frames, grip)[:, 2], report["rest_z"], atol=1e-5)
    assert torch.isfinite(_act(path)).all()  # another batch size than the one it was traced with
    # the policy file hands its module back: the same estimates, and composed again, the same policy
    back = perception_from_policy(path)
    assert isinstance(back.readout, KeypointReadout) and back.view == module_parts.view
    np.testing.assert_allclose(back.estimate(frames, grip), module_parts.estimate(frames, grip), rtol=0, atol=1e-5)
    torch.testing.assert_close(_act(compose_policy(path, controller, tmp_path / "again.pt")), _act(path), rtol=0,
                               atol=1e-6)
    measured = load_eval_script("module_on_policy").main([str(path), "--splits", "train", "--episodes", "1",
                                                          "--json", str(tmp_path / "m.json")])
    row = measured["policies"][str(path)]["train"]
    assert sum(row[ph]["all"]["frames"] for ph in ("far", "near", "lifted")) == 50  # every step of the episode
    # its card says where the module places the block from: the calibration a robot's camera must match
    card = load_eval_script("ship_policy").main([str(controller), "--name", "kp", "--episodes", "1", "--splits",
                                                "train", "--out-dir", str(tmp_path), "--perception", str(encoder_file)])
    assert card["perception"]["nominal_camera"] == report["nominal_camera"]
    text = " ".join((tmp_path / "kp.md").read_text().split())
    assert "to find the block and the gripper in the image" in text and "regress" not in text
    assert f"z = {report['rest_z']:.3f} m" in text and "calibration is in the weights" in text
    saved = torch.load(encoder_file, weights_only=True)
    saved["readout"].pop("camera")
    torch.save(saved, tmp_path / "damaged.pt")
    with pytest.raises(ValueError, match="damaged keypoint read-out .*'camera'"):
        load_perception(tmp_path / "damaged.pt")
    saved = torch.load(encoder_file, weights_only=True)
    saved["readout"]["rest_z"] += 0.1  # the file names another calibration than its weights hold
    torch.save(saved, tmp_path / "disagrees.pt")
    with pytest.raises(ValueError, match="calibration .*rest_z"):
        load_perception(tmp_path / "disagrees.pt")


@pytest.mark.parametrize("readout", ["mlp+gripper", "keypoint"])
def test_a_composed_policy_exports_to_onnx_and_acts_as_its_torchscript_file(parts, readout, tmp_path):
    """The module's branch (a keypoint read-out's spatial softmax and ray cast included) and the controller in one
    ONNX graph: ONNX Runtime gives the TorchScript file's actions, its recurrent state fed back."""
    import onnxruntime

    from robo_asym.deploy.export import onnx_names

    _, controller = parts
    encoder_file = _probe(tmp_path, "--readout", readout)
    script = torch.jit.load(str(compose_policy(encoder_file, controller, tmp_path / "policy.pt")))
    path = compose_policy(encoder_file, controller, tmp_path / "policy.onnx", "onnx")
    meta = json.loads(path.with_suffix(".onnx.json").read_text())
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    inputs, outputs = onnx_names(len(meta["hidden"]))
    g = torch.Generator().manual_seed(3)
    hidden = tuple(torch.zeros(1, *shape) for shape, _ in meta["hidden"])
    state, prev = [h.numpy() for h in hidden], torch.zeros(1, 4)
    for t in range(4):
        image = torch.randint(0, 256, (1, SIZE, SIZE, 3), generator=g, dtype=torch.uint8)
        proprio = torch.tensor([[1.3, 0.75, 0.45] + [0.0] * 7]) + 0.1 * torch.randn(1, 10, generator=g)
        goal = torch.tensor([[1.3, 0.8, 0.42]]) + 0.05 * torch.randn(1, 3, generator=g)
        first = torch.tensor([t == 0])
        with torch.no_grad():
            want, hidden = script(image, proprio, goal, prev, hidden, first)
        got, *state = session.run(outputs, dict(zip(inputs, [image.numpy(), proprio.numpy(), goal.numpy(),
                                                             prev.numpy(), *state, first.numpy()])))
        np.testing.assert_allclose(got, want.numpy(), rtol=1e-4, atol=1e-5)
        prev = want


def test_a_composed_policys_module_starts_a_student_or_a_run_and_a_plain_policy_is_refused(parts, tmp_path, capsys):
    """--init-encoder POLICY.pt: the encoder of a shipped composed policy's module starts a DAgger student (or an
    RL actor), so that a module whose encoder file is gone still starts one; a policy without one is refused."""
    from robo_asym.distill import Distiller
    from robo_asym.distill.cli import preset_base
    from robo_asym.networks.pretrained import read_encoder

    encoder_file, controller = parts
    composed = compose_policy(encoder_file, controller, tmp_path / "composed.pt")
    student = dataclasses.replace(preset_base("debug"), iterations=1, episodes_per_iteration=1,
                                  updates_per_iteration=0, eval_episodes=1, eval_splits=("train",), eval_every=0,
                                  torch_threads=1, init_encoder=str(composed))
    capsys.readouterr()
    run = Distiller(student, tmp_path / "student", progress=False)
    assert "robo-asym distill: warning: --init-encoder" in capsys.readouterr().err  # push frames, a reach student
    saved = read_encoder(encoder_file)
    for net in (run.policy.actor, run.policy.actor_target):
        mine = net.encoder.state_dict()
        assert set(mine) == set(saved["state_dict"])
        for key, value in mine.items():
            assert torch.equal(value, saved["state_dict"][key]), key
    run.run()
    plain = export_policy(tmp_path / "student", tmp_path / "plain.pt")  # a recurrent pixel policy, not composed
    with pytest.raises(ValueError, match="only a composed policy .* holds a perception module"):
        Distiller(dataclasses.replace(student, init_encoder=str(plain)), tmp_path / "refused", progress=False)
    assert not (tmp_path / "refused").exists()
