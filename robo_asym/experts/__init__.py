"""Scripted experts: privileged controllers that prove each task stays solvable under randomisation."""

from robo_asym.experts.scripted import EXPERTS, PickAndPlaceExpert, PushExpert, ReachExpert, scripted

__all__ = ["EXPERTS", "PickAndPlaceExpert", "PushExpert", "ReachExpert", "scripted"]
