"""DAgger distillation (Ross, Gordon & Bagnell 2011) of a privileged teacher into the image student.

The student is exactly the RL actor (:class:`robo_asym.algorithms.policy.ActorPolicy`), so a distilled
run evaluates and exports like a trained one. See :mod:`robo_asym.distill.dagger` for the algorithm.
"""

from robo_asym.distill.config import DistillConfig
from robo_asym.distill.dagger import Distiller, distill, train_config_for
from robo_asym.distill.data import LabelledReplay, student_loss
from robo_asym.distill.teacher import check_teacher_run, load_teacher

__all__ = ["DistillConfig", "Distiller", "LabelledReplay", "check_teacher_run", "distill", "load_teacher",
           "student_loss", "train_config_for"]
