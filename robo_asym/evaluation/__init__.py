"""Evaluation: policies rolled out on randomisation splits, success with Wilson intervals."""

from robo_asym.evaluation.core import AgentPolicy, ExpertPolicy, evaluate, summarise, wilson_interval

__all__ = ["AgentPolicy", "ExpertPolicy", "evaluate", "summarise", "wilson_interval"]
