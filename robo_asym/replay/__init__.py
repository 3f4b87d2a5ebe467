"""Episode replay with sequence sampling and hindsight goal relabelling (pure numpy)."""

from robo_asym.replay.buffer import EpisodeReplay, SequenceSample
from robo_asym.replay.her import HER_STRATEGIES, HerBatch, relabel, relabel_probability

__all__ = [
    "EpisodeReplay",
    "SequenceSample",
    "HER_STRATEGIES",
    "HerBatch",
    "relabel",
    "relabel_probability",
]
