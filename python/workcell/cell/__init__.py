"""workcell.cell: the cell harness (`LockstepCell`: a launch file on a private bus) and the
clients every trial, test, the demo and the executor command the cell with. docs/python_nodes.md."""
from .clients import (CMD, GRIPPER, STATUS, Ack, CellError, ControllerClient, GripperClient, MotionError,
                      OperatorClient, PlannerClient, controller_command, pose_matrix, pose_msg, robot_channels)
from .lockstep import LockstepCell, RobotClients

__all__ = ["CMD", "GRIPPER", "STATUS", "Ack", "CellError", "ControllerClient", "GripperClient", "MotionError",
           "OperatorClient", "PlannerClient", "controller_command", "pose_matrix", "pose_msg", "robot_channels",
           "LockstepCell", "RobotClients"]
