"""The perception probe's read-outs and its ablation rows (eval/perception_probe.py --readout, --ablate)."""

import argparse

import numpy as np
import pytest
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
