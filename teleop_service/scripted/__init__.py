"""A scripted operator: solves simulated tasks through the same device semantics a person uses
(clutched relative controller motions, grip, thumb joystick, head-tracking buttons), from ground truth."""

from teleop_service.scripted.operator import Observation, ScriptedOperator

__all__ = ["Observation", "ScriptedOperator"]
