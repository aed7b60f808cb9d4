"""Prosthesis controllers of paper §IV–§V: the subsystem RES-CLF, the force-sensing ID-CLF-QP
(eq. (ID-CLF-QP+Ff+Fg)) and its no-sensor variant, the PD baseline, the safety layer, and the
``ProsthesisController`` Drake system."""

from hzd_drake.controllers.bench import tick_benchmark
from hzd_drake.controllers.clf import ResClf, output_dynamics
from hzd_drake.controllers.config import ControllerConfig, load_config
from hzd_drake.controllers.gait import Gait, GaitLike, controller_outputs, human_data_gait, prosthesis_contacts, surface_state
from hzd_drake.controllers.gait_signals import sensor_vectors
from hzd_drake.controllers.id_clf_qp import IdClfQp, QpData, QpSolution
from hzd_drake.controllers.pd import output_pd
from hzd_drake.controllers.prosthesis_controller import (
    CONTROLLER_MODES,
    GROUND_FORCE_X,
    Command,
    Memory,
    ProsthesisControl,
    ProsthesisController,
)
from hzd_drake.controllers.safety import Status
from hzd_drake.controllers.subsystem import ContactSet, socket_jacobian

__all__ = [
    "CONTROLLER_MODES", "GROUND_FORCE_X", "Command", "ContactSet", "ControllerConfig", "Gait", "GaitLike", "IdClfQp", "Memory",
    "ProsthesisControl", "ProsthesisController", "QpData", "QpSolution", "ResClf", "Status", "controller_outputs",
    "human_data_gait", "load_config", "output_dynamics", "output_pd", "prosthesis_contacts", "sensor_vectors",
    "socket_jacobian", "surface_state", "tick_benchmark",
]
