"""Is the controller behind the command topic the one the config describes? (pure, no ROS)

A ``forward_velocity_controller`` takes the same ``Float64MultiArray`` as a position controller:
targets would become rad/s and the arm would keep moving after a stop. A joint order that differs
from the controller's permutes the targets while the limit check, in the config's order, passes.
A trajectory controller given a subset of its joints rejects every goal. The explorer reads the
controller's parameters through the standard parameter service (``joints``, and
``command_interfaces`` for joint_trajectory_controller or ``interface_name`` for the forward
command controllers) and refuses to start on any of these.
"""
from __future__ import annotations

from typing import Optional, Sequence

CONTROLLER_PARAMETERS = ("joints", "command_interfaces", "interface_name")


def check_controller(node: str, joints: Optional[Sequence[str]], command_interfaces: Optional[Sequence[str]],
                     interface_name: Optional[str], config_joints: Sequence[str], command_type: str) -> str:
    """'' when the controller ``node`` fits the config, else the refusal naming what differs."""
    want = list(config_joints)
    if not joints:
        return f"controller {node}: has no 'joints' parameter (is it a ros2_control controller?)"
    have = list(joints)
    interfaces = list(command_interfaces or ([interface_name] if interface_name else []))
    if command_type == "trajectory":
        if interfaces and "position" not in interfaces:
            return (f"controller {node}: command_interfaces={interfaces}: a trajectory of positions needs the "
                    f"'position' command interface")
        if set(have) != set(want):
            return (f"controller {node}: joints={have} but the config's joints.names={want}: a trajectory controller "
                    f"rejects every goal that does not name all its joints (missing {sorted(set(have) - set(want))}, "
                    f"unknown {sorted(set(want) - set(have))})")
        return ""
    if interfaces != ["position"]:
        return (f"controller {node}: interface_name={interface_name!r}: Float64MultiArray targets are positions "
                f"only for a position controller (forward_position_controller); a velocity controller would take "
                f"them as rad/s and keep the arm moving")
    if have != want:
        return (f"controller {node}: joints={have} but the config's joints.names={want}: Float64MultiArray values are "
                f"taken in the controller's order; list joints.names in that order")
    return ""
