"""The torch-free kinds (:mod:`robo_asym.algorithms.kinds`) are exactly the kinds the networks build: one source
of truth that the configs validate against, without importing torch."""

import subprocess
import sys
from typing import get_args

import robo_asym.networks as networks
from robo_asym.algorithms import config as agent_config
from robo_asym.algorithms import kinds
from robo_asym.networks import critics


def test_networks_reexport_the_kinds_module():
    for name in kinds.__all__:
        assert getattr(networks, name) is getattr(kinds, name), name
    for name in ("ActorKind", "CriticKind", "CoreKind", "EncoderPrecision", "EncoderHead", "ACTOR_KINDS",
                 "CRITIC_KINDS", "CORE_KINDS", "ENCODER_PRECISIONS", "ENCODER_HEADS"):
        assert getattr(agent_config, name) is getattr(kinds, name), name


def test_actor_kinds_match_the_actor_classes():
    """Every kind has one class, and the class reads what ACTOR_READS says, so PIXEL_ACTOR_KINDS (derived from
    the table) is what the builders would derive from the classes."""
    assert tuple(networks.ACTOR_CLASSES) == kinds.ACTOR_KINDS == get_args(kinds.ActorKind)
    assert tuple(kinds.ACTOR_READS) == kinds.ACTOR_KINDS
    for kind, cls in networks.ACTOR_CLASSES.items():
        assert (cls.reads_image, cls.reads_state, cls.reads_percept) == tuple(kinds.ACTOR_READS[kind]), kind
    from_classes = tuple(k for k, c in networks.ACTOR_CLASSES.items() if c.reads_image and not c.reads_state)
    assert kinds.PIXEL_ACTOR_KINDS == from_classes == ("recurrent", "frame-stack")
    assert kinds.PERCEPT_ACTOR_KINDS == tuple(k for k, c in networks.ACTOR_CLASSES.items() if c.reads_percept)
    assert kinds.PERCEPT_ACTOR_KINDS == ("recurrent-percept",)
    assert not set(kinds.PERCEPT_ACTOR_KINDS) & set(kinds.PIXEL_ACTOR_KINDS)
    assert not any(kinds.ACTOR_READS[k].state for k in kinds.PERCEPT_ACTOR_KINDS)


def test_critic_kinds_have_one_row_each():
    """The critics read CRITIC_READS itself (no second copy), so one row per kind is all there is to check."""
    assert critics.CRITIC_READS is kinds.CRITIC_READS
    assert tuple(kinds.CRITIC_READS) == kinds.CRITIC_KINDS == get_args(kinds.CriticKind)
    assert kinds.HISTORY_CRITIC_KINDS == tuple(k for k, r in kinds.CRITIC_READS.items() if r.history)


def test_kinds_module_imports_no_torch():
    code = "import sys, robo_asym.algorithms.config, robo_asym.algorithms.kinds; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
