"""The perception probe's read-outs and its ablation rows (eval/perception_probe.py --readout, --ablate)."""

import argparse
import dataclasses

import numpy as np
import pytest
import torch
from eval_scripts import load_eval_script

from robo_asym.algorithms.config import AgentConfig
from robo_asym.randomisation import get_split


def _probe():
    return load_eval_script("perception_probe")


def _args(readout, updates=300):
    return argparse.Namespace(seed=0, encoder_head="flatten", encoder_channels=4, feature_dim=8, readout=readout,
                              updates=updates, batch=32, aug=AgentConfig(augment=False))


def test_the_gripper_read_out_uses_the_gripper_and_the_others_cannot():
    """Blank images, a block 5 cm beside a gripper that moves: only the gripper says where the block is."""
    probe = _probe()
    rng = np.random.default_rng(0)
    images = np.zeros((256, 24, 24, 3), np.uint8)
    gripper = rng.uniform(-0.2, 0.2, (256, 3)).astype(np.float32)
    block = gripper + np.float32([0.05, 0.0, 0.0])
    errors = {}
    for readout in ("linear", "mlp+gripper"):
        net, norm = probe.train_probe(images, block, _args(readout), gripper=gripper)
        errors[readout] = np.linalg.norm(probe.errors_cm(net, norm, images, block, gripper=gripper), axis=1).mean()
    assert errors["mlp+gripper"] < 0.25 * errors["linear"], errors
    with pytest.raises(ValueError, match="needs the gripper"):
        probe.errors_cm(net, norm, images, block)  # the gripper read-out refuses to guess without it
    with pytest.raises(ValueError, match="unknown probe read-out 'gripper'.*mlp\\+gripper"):
        probe.Probe(24, readout="gripper")


def test_ablations_drop_one_group_each_and_keep_the_rest():
    probe = _probe()
    base = get_split("train")
    rows = probe.ablations("train")
    assert sorted(rows) == sorted(f"train without {g}" for g in base.groups)
    for name, split in rows.items():
        dropped = name.removeprefix("train without ")
        assert dropped not in split.groups
        assert {g: p for g, p in base.groups.items() if g != dropped} == split.groups
    args = probe.parse_args(["--ablate", "--test-splits", "val"])
    assert list(args.ablations) == list(rows)
    with pytest.raises(SystemExit):
        probe.parse_args(["--ablate", "--train-split", "none"])  # nothing to ablate


def test_the_shift_moves_the_keypoint_labels_with_the_picture():
    probe = _probe()
    images = torch.zeros((16, 30, 30, 3), dtype=torch.uint8)
    rng = np.random.default_rng(0)
    where = rng.integers(6, 24, (16, 2))  # (row, col) of one bright pixel each
    for i, (r, c) in enumerate(where):
        images[i, r, c] = 255
    labels = torch.tensor([[c + 0.5, r + 0.5] for r, c in where], dtype=torch.float32) / 30
    shifted, moved = probe.shift_with_pixels(images, labels, 4, torch.Generator().manual_seed(1))
    found = [np.argwhere(shifted[i, :, :, 0].numpy() == 255)[0] for i in range(16)]
    np.testing.assert_allclose(moved.numpy() * 30, [[c + 0.5, r + 0.5] for r, c in found], atol=1e-5)
    assert not np.allclose(moved.numpy(), labels.numpy())  # they did move


def test_the_keypoint_read_out_finds_the_block_and_the_gripper():
    """Synthetic frames: a white 3x3 block and a grey 3x3 gripper at random places. The read-out learns their
    pixels (and its errors_cm are those pixels placed through the camera it was given)."""
    from robo_asym.geometry import CameraGeometry

    probe = _probe()
    rng = np.random.default_rng(0)
    n, size = 384, 36
    images = np.zeros((n, size, size, 3), np.uint8)
    pixels = np.zeros((n, 4), np.float32)
    for i in range(n):
        for k, value in enumerate((255, 120)):
            r, c = rng.integers(10, 26, 2)
            images[i, r - 1 : r + 2, c - 1 : c + 2] = value
            pixels[i, 2 * k : 2 * k + 2] = (c + 0.5, r + 0.5)
    args = _args("keypoint", updates=400)
    args.aug = AgentConfig(augment=True, aug_pad=2)
    s = np.sqrt(0.5)
    camera = CameraGeometry(np.array([-1.0, 0.0, 1.0]), np.array([[0.0, s, -s], [-1.0, 0.0, 0.0], [0.0, s, s]]),
                            45.0, size)
    with pytest.raises(ValueError, match="nominal camera"):
        probe.train_probe(images, np.zeros((n, 3), np.float32), args, pixels=pixels)
    net, norm = probe.train_probe(images, np.zeros((n, 3), np.float32), args, pixels=pixels, view=(camera, 0.0))
    found = probe.keypoint_pixels(net, images)
    error = np.linalg.norm((found - pixels).reshape(n, 2, 2), axis=2).mean(0)
    spread = np.linalg.norm((pixels - pixels.mean(0)).reshape(n, 2, 2), axis=2).mean(0)
    assert (error < 0.35 * spread).all(), (error, spread)
    gripper = np.zeros((n, 3), np.float32)
    placed = probe.keypoint_world(net, found, gripper)
    np.testing.assert_allclose(probe.errors_cm(net, norm, images, np.zeros((n, 3)), gripper=gripper),
                               placed * 100, rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("extra, match", [
    (["--rotate-deg", "3"], "random shift only"),
    (["--target", "block-gripper"], "--target block"),
    (["--task", "pick_and_place"], "--task push"),
    (["--camera", "wrist"], "valid with keypoint: front, side"),
])
def test_the_keypoint_read_out_refuses_what_it_cannot_do(extra, match, capsys):
    with pytest.raises(SystemExit):
        _probe().parse_args(["--readout", "keypoint", *extra])
    assert match in capsys.readouterr().err


def test_keypoint_frames_carry_true_pixels_and_serve_a_probe_without_them(tmp_path, monkeypatch):
    """collect(keypoints=True) adds each frame's block and gripper pixels through that episode's camera; its
    cached frames are read back by a probe that does not ask for them, without rendering again."""
    import robo_asym
    from robo_asym.envs import EnvConfig

    probe = _probe()
    env = EnvConfig(task="push", randomization="train", image_size=48)
    images, positions = probe.collect(env, 6, seed=3, cache=tmp_path, keypoints=True)
    assert positions.shape == (6, 10)
    assert ((positions[:, 6:] > 0) & (positions[:, 6:] < 48)).all()  # in the picture
    first = probe.collect(env.replace(randomization="none"), 3, seed=3, keypoints=True)[1]
    np.testing.assert_allclose(first[0, :6], positions[0, :6])  # the same block and gripper in the world...
    assert np.abs(first[0, 6:8] - positions[0, 6:8]).max() > 0.3  # ...seen through another camera draw
    monkeypatch.setattr(robo_asym, "make", lambda *a, **k: pytest.fail("rendered again"))
    again, plain = probe.collect(env, 6, seed=3, cache=tmp_path)
    np.testing.assert_array_equal(again, images)
    np.testing.assert_array_equal(plain, positions[:, :6])


def test_the_colour_jitter_reaches_both_read_outs_training_images(monkeypatch, capsys):
    probe = _probe()
    args = probe.parse_args(["--colour-jitter", "0.3"])
    assert args.aug.aug_colour_jitter == 0.3 and args.aug.augment
    # the regression read-outs train on the learner's weak_augment of these settings: relit images
    seen = []
    real_augment = probe.weak_augment
    monkeypatch.setattr(probe, "weak_augment", lambda x, cfg, g: seen.append((x, out := real_augment(x, cfg, g)))
                        or out)
    images = np.random.default_rng(1).integers(0, 255, (16, 24, 24, 3), dtype=np.uint8)
    reg = _args("mlp", updates=2)
    reg.aug = dataclasses.replace(args.aug, aug_pad=0)  # no shift: only the jitter can change the images
    probe.train_probe(images, np.zeros((16, 3), np.float32), reg)
    assert len(seen) == 2 and all(not torch.equal(x, y) for x, y in seen)
    for bad, match in ((["--augment", "none"], "need an augmentation"),
                       (["--image-kind", "depth"], "would corrupt a depth camera")):
        with pytest.raises(SystemExit):
            probe.parse_args(["--colour-jitter", "0.3", *bad])
        assert match in capsys.readouterr().err
    # the keypoint read-out does its own shift (labels move with it), so it must call the jitter itself
    strengths = []
    real = probe.colour_jitter
    monkeypatch.setattr(probe, "colour_jitter", lambda x, s, g: strengths.append(s) or real(x, s, g))
    n, size = 32, 36
    images = np.random.default_rng(0).integers(0, 255, (n, size, size, 3), dtype=np.uint8)
    kp = _args("keypoint", updates=3)
    kp.aug = AgentConfig(augment=True, aug_pad=2, aug_colour_jitter=0.3)
    from robo_asym.geometry import CameraGeometry

    s = np.sqrt(0.5)
    camera = CameraGeometry(np.array([-1.0, 0.0, 1.0]), np.array([[0.0, s, -s], [-1.0, 0.0, 0.0], [0.0, s, s]]),
                            45.0, size)
    probe.train_probe(images, np.zeros((n, 3), np.float32), kp, pixels=np.full((n, 4), 18.0, np.float32),
                      view=(camera, 0.0))
    assert strengths == [0.3] * 3
