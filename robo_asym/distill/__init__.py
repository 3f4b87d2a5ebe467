"""DAgger distillation (Ross, Gordon & Bagnell 2011) of a privileged teacher into the image student.

The student is exactly the RL actor (:class:`robo_asym.algorithms.policy.ActorPolicy`), so a distilled
run evaluates and exports like a trained one. A module student (``percept_module``) is the percept controller
on a frozen perception module's estimates, exported with the module as the composed pixel policy. See
:mod:`robo_asym.distill.dagger` for the algorithm.

:class:`DistillConfig` is torch-free and imported eagerly; the rest is imported on first access (module
``__getattr__``), so that ``robo-asym distill --help`` never imports torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from robo_asym._lazy import lazy_exports
from robo_asym.distill.config import DistillConfig

if TYPE_CHECKING:
    from robo_asym.distill.dagger import Distiller, distill, train_config_for
    from robo_asym.distill.data import LabelledReplay, student_loss
    from robo_asym.distill.teacher import check_teacher_run, load_teacher

#: The torch-side names and the submodule each is imported from on first access.
_LAZY = {
    "Distiller": "dagger",
    "distill": "dagger",
    "train_config_for": "dagger",
    "LabelledReplay": "data",
    "student_loss": "data",
    "check_teacher_run": "teacher",
    "load_teacher": "teacher",
}

__all__ = ["DistillConfig", "Distiller", "LabelledReplay", "check_teacher_run", "distill", "load_teacher",
           "student_loss", "train_config_for"]


__getattr__, __dir__ = lazy_exports(__name__, _LAZY, __all__)
