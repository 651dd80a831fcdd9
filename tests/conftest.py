"""Test-run wide ROS settings: a private ROS_DOMAIN_ID and localhost discovery.

Set here, at import, before any test imports rclpy, so the whole run (and every process it
starts with :func:`sm_msgs_py.ros_env.child_env`) stays in its own DDS domain on this host.
"""
import os

from sm_msgs_py import ros_env

DOMAIN_ID = ros_env.claim_domain_id()
ros_env.configure(os.environ, DOMAIN_ID)
os.environ.setdefault("MPLBACKEND", "Agg")
