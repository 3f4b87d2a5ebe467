"""DAgger teachers: privileged policies that label every step the mixture visits.

A teacher reads the full observation dict, ``state`` included: that is the teacher's right, not
the student's. Two kinds:

* ``expert``: the task's scripted controller (:mod:`robo_asym.experts`), one per parallel episode.
* a run directory of a trained **state** actor (``actor="state"``, the privileged oracle), acting
  with its ``eval_weights`` and no exploration noise.

The teacher is asked at every step, also where the student drives, so a stateful expert sees the
states of the student's episodes. The distiller then tells it the action that ran (``executed``), so a
scripted expert's latency detector judges the robot's motion against what the robot was sent, not
against the expert's own label.

Both follow :class:`robo_asym.evaluation.core.RolloutPolicy`: ``reset(K)``, ``act(obs, first) -> (K, A)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from robo_asym.evaluation import AgentPolicy, ExpertPolicy

EXPERT = "expert"


def check_teacher_run(config: dict[str, Any], task: str, where: str) -> None:
    """Refuse a teacher run whose actor is not a state actor or which trained another task."""
    from robo_asym.config import TrainConfig

    cfg = TrainConfig.from_dict(config)
    if cfg.agent.actor != "state":
        raise ValueError(f"teacher {where} has actor {cfg.agent.actor!r}; a DAgger teacher must be a privileged "
                         "state actor (actor='state'), which reads the simulator state the student never sees")
    if cfg.task != task:
        raise ValueError(f"teacher {where} was trained on task {cfg.task!r}, but this distillation is for {task!r}")


def load_teacher(teacher: str, task: str) -> Any:
    """The teacher named by ``teacher`` (``"expert"`` or a state-actor run directory / checkpoint) for
    ``task``; ``ValueError`` (before any env work) for a missing, non-state or other-task run."""
    if teacher == EXPERT:
        from robo_asym.experts.scripted import EXPERTS

        if task not in EXPERTS:
            raise ValueError(f"no scripted expert for task {task!r}; experts exist for {sorted(EXPERTS)}")
        return ExpertPolicy(task)
    from robo_asym.deploy.export import load_agent
    from robo_asym.train.checkpoint import load_checkpoint

    if not Path(teacher).exists():
        raise ValueError(f"--teacher must be 'expert' or a run directory / checkpoint; {teacher} does not exist")
    check_teacher_run(load_checkpoint(teacher)["config"], task, teacher)
    agent, cfg, _ = load_agent(teacher)
    return AgentPolicy(agent, cfg.eval_weights)
