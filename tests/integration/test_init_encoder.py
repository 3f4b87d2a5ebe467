"""A perception-pretrained encoder starts a run's actor: eval/perception_probe.py --save-encoder FILE, then
robo-asym train --init-encoder FILE; what does not fit is refused before the run directory exists."""

import dataclasses
import json

import pytest
import torch
from eval_scripts import load_eval_script

from robo_asym.config import TrainConfig, load_preset
from robo_asym.networks.pretrained import read_encoder
from robo_asym.train.cli import train_main
from robo_asym.train.loop import Trainer


def _probe_module():
    return load_eval_script("perception_probe")


@pytest.fixture(scope="module")
def encoder_file(tmp_path_factory):
    """A probe trained for a few updates on push frames at 32 px, with the debug preset's encoder size."""
    out = tmp_path_factory.mktemp("probe")
    _probe_module().main(["--task", "push", "--image-size", "32", "--frames", "12", "--test-frames", "6",
                          "--updates", "3", "--batch", "4", "--test-splits", "train", "--torch-threads", "1",
                          "--encoder-channels", "8", "--feature-dim", "16", "--json", str(out / "probe.json"),
                          "--save-encoder", str(out / "encoder.pt")])
    return out / "encoder.pt"


def _only_the_encoder_was_loaded(actor, target, saved, cold_actor) -> set[str]:
    """The actor's and its target's encoders hold the file's weights; everything else in the actor is the
    seeded initialisation of a run without the file (``cold_actor``). Returns the encoder's keys."""
    for net in (actor, target):
        for key, value in net.encoder.state_dict().items():
            assert torch.equal(value, saved["state_dict"][key]), key
    encoder_keys = {"encoder." + k for k in saved["state_dict"]}
    weights = actor.state_dict()
    assert any(not torch.equal(weights[k], cold_actor[k]) for k in encoder_keys)  # it was not the seeded init
    for key in set(weights) - encoder_keys:  # memory and heads: the seeded initialisation, as without the file
        assert torch.equal(weights[key], cold_actor[key]), key
    return encoder_keys


def base() -> TrainConfig:
    return dataclasses.replace(load_preset("debug"), total_steps=100, warmup_steps=50, torch_threads=1)


def test_the_saved_encoder_starts_the_actor_and_its_target_and_nothing_else(encoder_file, tmp_path, capsys):
    saved = read_encoder(encoder_file)
    assert saved["meta"]["task"] == "push" and set(saved["meta"]["error_cm"]) == {"train"}
    cold = Trainer(base(), tmp_path / "cold", progress=False)
    cold_actor = {k: v.clone() for k, v in cold.agent.actor.state_dict().items()}
    cold._close()
    capsys.readouterr()
    copy = tmp_path / "encoder.pt"
    copy.write_bytes(encoder_file.read_bytes())
    cfg = dataclasses.replace(base(), init_encoder=str(copy))
    warm = Trainer(cfg, tmp_path / "warm", progress=False)
    assert "trained on other frames (this run vs it): task: 'reach' vs 'push'" in capsys.readouterr().err
    encoder_keys = _only_the_encoder_was_loaded(warm.agent.actor, warm.agent.actor_target, saved, cold_actor)
    # the actor's optimiser existed before the load: it must hold the loaded parameters themselves
    optimised = {id(p) for group in warm.agent.learner.actor_opt.param_groups for p in group["params"]}
    assert all(id(p) in optimised for p in warm.agent.actor.encoder.parameters())
    warm.run()
    assert json.loads((tmp_path / "warm" / "config.json").read_text())["config"]["init_encoder"] == str(copy)
    # the file is read once, at the start: with it gone, the run still resumes and loads for eval/export
    copy.unlink()
    after = Trainer(None, tmp_path / "warm", resume=True, total_steps=150, progress=False)
    assert after.env_steps == 100 and torch.equal(after.agent.actor.state_dict()[next(iter(encoder_keys))],
                                                  warm.agent.actor.state_dict()[next(iter(encoder_keys))])
    after.run()
    from robo_asym.deploy.export import load_agent
    assert load_agent(tmp_path / "warm")[1].init_encoder == str(copy)


def test_what_does_not_fit_is_refused_before_the_run_directory_exists(encoder_file, tmp_path, capsys):
    cfg = dataclasses.replace(base(), init_encoder=str(encoder_file))
    wider = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, encoder_channels=16))
    bigger = dataclasses.replace(cfg, env=cfg.env.replace(image_size=48))
    not_one = tmp_path / "not_an_encoder.pt"
    torch.save({"agent": {}}, not_one)
    saved = read_encoder(encoder_file)
    no_arch, other_weights = tmp_path / "no_arch.pt", tmp_path / "other_weights.pt"
    torch.save({**saved, "arch": {k: v for k, v in saved["arch"].items() if k != "strides"}}, no_arch)
    wide = {"channels": 16}  # the tensors of a 16-channel encoder under the file's 8-channel architecture
    from robo_asym.networks.encoders import ConvEncoder
    a = {**saved["arch"], **wide}
    torch.save({**saved, "state_dict": ConvEncoder(tuple(a["image_shape"]), a["channels"], a["strides"],
                                                   a["feature_dim"], a["head"]).state_dict()}, other_weights)
    depth = dataclasses.replace(cfg, env=cfg.env.replace(image_kind="depth"))  # colour weights cannot read depth
    for bad, match in ((wider, r"channels: 16 vs 8"), (bigger, r"image_shape: \[48, 48, 3\] vs \[32, 32, 3\]"),
                       (depth, "reads rgb images and this run's camera gives depth"),
                       (dataclasses.replace(cfg, init_encoder=str(tmp_path / "nowhere.pt")), "no such file"),
                       (dataclasses.replace(cfg, init_encoder=str(not_one)), "not an encoder file"),
                       (dataclasses.replace(cfg, init_encoder=str(no_arch)), r"architecture lacks \['strides'\]"),
                       (dataclasses.replace(cfg, init_encoder=str(other_weights)),
                        "weights do not fit its own architecture.*size mismatch")):
        with pytest.raises(ValueError, match=match):
            Trainer(bad, tmp_path / "refused", progress=False)
        assert not (tmp_path / "refused").exists()
    with pytest.raises(ValueError, match="give one of them"):
        dataclasses.replace(cfg, init_actor=str(tmp_path))
    with pytest.raises(ValueError, match=r"actor 'state' has none; valid actors: \['recurrent', 'frame-stack'\]"):
        dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, actor="state"))
    capsys.readouterr()
    assert train_main(["--preset", "debug", "--init-encoder", str(tmp_path / "nowhere.pt"),
                       "--out", str(tmp_path / "cli")]) != 0
    assert "no such file" in capsys.readouterr().err and not (tmp_path / "cli").exists()


def _student(**changes):
    """The debug preset's 32 px reach student, with one DAgger iteration of one episode and no updates."""
    from robo_asym.distill.cli import preset_base

    fields = dict(iterations=1, episodes_per_iteration=1, updates_per_iteration=0, eval_episodes=1,
                  eval_splits=("train",), eval_every=0, torch_threads=1)
    return dataclasses.replace(preset_base("debug"), **{**fields, **changes})


def test_a_distillation_student_starts_from_the_saved_encoder_and_what_does_not_fit_is_refused(
        encoder_file, tmp_path, capsys):
    """robo-asym distill --init-encoder FILE: the same load as train's, for the DAgger student."""
    from robo_asym.cli import main as cli_main
    from robo_asym.distill import Distiller

    saved = read_encoder(encoder_file)
    cold = Distiller(_student(), tmp_path / "cold", progress=False)
    cold_actor = {k: v.clone() for k, v in cold.policy.actor.state_dict().items()}
    cold.close()
    capsys.readouterr()
    warm = Distiller(_student(init_encoder=str(encoder_file)), tmp_path / "warm", progress=False)
    assert "robo-asym distill: warning: --init-encoder" in capsys.readouterr().err
    _only_the_encoder_was_loaded(warm.policy.actor, warm.policy.actor_target, saved, cold_actor)
    warm.close()
    written = json.loads((tmp_path / "warm" / "config.json").read_text())
    assert written["distill"]["init_encoder"] == written["config"]["init_encoder"] == str(encoder_file)

    wider = _student(init_encoder=str(encoder_file))
    wider = dataclasses.replace(wider, agent=dataclasses.replace(wider.agent, encoder_channels=16))
    with pytest.raises(ValueError, match=r"channels: 16 vs 8"):
        Distiller(wider, tmp_path / "refused", progress=False)
    assert not (tmp_path / "refused").exists()
    capsys.readouterr()
    assert cli_main(["distill", "--teacher", "expert", "--preset", "debug", "--init-encoder",
                     str(tmp_path / "nowhere.pt"), "--out", str(tmp_path / "cli")]) != 0
    assert "no such file" in capsys.readouterr().err and not (tmp_path / "cli").exists()


def test_the_probe_refuses_a_save_path_it_cannot_write_before_any_frame(tmp_path, capsys, monkeypatch):
    probe = _probe_module()
    monkeypatch.setattr(probe, "collect", lambda *a, **k: pytest.fail("frames were collected"))
    with pytest.raises(SystemExit):
        probe.main(["--save-encoder", str(tmp_path), "--frames", "12"])
    assert f"--save-encoder {tmp_path} is a directory" in capsys.readouterr().err


def _encoder_unchanged_and_the_rest_trained(actor, target, saved, before) -> None:
    for net in (actor, target):
        for key, value in net.encoder.state_dict().items():
            assert torch.equal(value, saved["state_dict"][key]), key
    after = actor.state_dict()
    assert any(not torch.equal(after[k], v) for k, v in before.items() if not k.startswith("encoder."))


def test_a_frozen_encoder_keeps_the_saved_weights_through_training_and_resume(encoder_file, tmp_path):
    """--freeze-encoder: the loaded CNN is a fixed perception module; the memory and heads still learn."""
    cfg = dataclasses.replace(base(), init_encoder=str(encoder_file))
    cfg = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, freeze_encoder=True))
    saved = read_encoder(encoder_file)
    run = Trainer(cfg, tmp_path / "frozen", progress=False)
    before = {k: v.clone() for k, v in run.agent.actor.state_dict().items()}
    optimised = {id(p) for group in run.agent.learner.actor_opt.param_groups for p in group["params"]}
    assert not any(id(p) in optimised for p in run.agent.actor.encoder.parameters())
    assert run.agent.policy.num_parameters() == sum(p.numel() for n, p in run.agent.actor.named_parameters()
                                                    if not n.startswith("encoder."))
    run.run()
    assert run.agent.learner.num_updates > 0
    _encoder_unchanged_and_the_rest_trained(run.agent.actor, run.agent.actor_target, saved, before)
    resumed = Trainer(None, tmp_path / "frozen", resume=True, total_steps=150, progress=False)
    assert resumed.agent.learner.cfg.freeze_encoder
    resumed.run()
    _encoder_unchanged_and_the_rest_trained(resumed.agent.actor, resumed.agent.actor_target, saved, before)


def test_a_frozen_student_encoder_keeps_the_saved_weights(encoder_file, tmp_path):
    from robo_asym.distill import Distiller

    student = _student(init_encoder=str(encoder_file), updates_per_iteration=4)
    student = dataclasses.replace(student, agent=dataclasses.replace(student.agent, freeze_encoder=True))
    run = Distiller(student, tmp_path / "frozen", progress=False)
    before = {k: v.clone() for k, v in run.policy.actor.state_dict().items()}
    run.run()
    assert run.updates == 4
    _encoder_unchanged_and_the_rest_trained(run.policy.actor, run.policy.actor_target, read_encoder(encoder_file),
                                            before)


def test_freezing_a_random_encoder_is_refused(tmp_path, capsys):
    frozen = dataclasses.replace(base().agent, freeze_encoder=True)
    with pytest.raises(ValueError, match="give init_encoder .* or init_actor"):
        dataclasses.replace(base(), agent=frozen)
    with pytest.raises(ValueError, match="give init_encoder"):
        dataclasses.replace(_student(), agent=dataclasses.replace(_student().agent, freeze_encoder=True))
    with pytest.raises(ValueError, match=r"actor 'state' has none; valid actors"):
        dataclasses.replace(frozen, actor="state")
    capsys.readouterr()
    assert train_main(["--preset", "debug", "--freeze-encoder", "--out", str(tmp_path / "cli")]) != 0
    assert "this run's start is random; give init_encoder" in capsys.readouterr().err
    assert not (tmp_path / "cli").exists()
