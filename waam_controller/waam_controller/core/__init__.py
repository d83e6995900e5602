"""Numeric core of the bead-geometry controller: no rclpy, no ROS messages, SI units."""

from .qp import box_increment_bounds, ControllerConfig, OK_STATUSES, OneStepQP, QPResult
from .safety import (Action, as_matrix, as_vector, Decision, loglog_command, LOGLOG_Y_FLOOR,
                     rate_box, Reason, SafetyFilter, Supervisor)
from .strategies import (ConstantStrategy, LogLogStrategy, make_strategy,
                         PredictiveStrategy, StepOutput, Strategy, STRATEGY_NAMES,
                         TickContext)
from .targets import (DH_MAX_TARGET, layer_direction, layer_target, LayerPlanner,
                      LayerRecorder, PreviousLayer, scanner_position, target_position)

__all__ = [
    'Action',
    'as_matrix',
    'as_vector',
    'box_increment_bounds',
    'ConstantStrategy',
    'ControllerConfig',
    'Decision',
    'DH_MAX_TARGET',
    'layer_direction',
    'layer_target',
    'LayerPlanner',
    'LayerRecorder',
    'loglog_command',
    'LOGLOG_Y_FLOOR',
    'LogLogStrategy',
    'make_strategy',
    'OK_STATUSES',
    'OneStepQP',
    'PredictiveStrategy',
    'PreviousLayer',
    'QPResult',
    'rate_box',
    'Reason',
    'SafetyFilter',
    'scanner_position',
    'StepOutput',
    'Strategy',
    'STRATEGY_NAMES',
    'Supervisor',
    'target_position',
    'TickContext',
]
