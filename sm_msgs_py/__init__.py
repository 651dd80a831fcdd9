"""sm_msgs_py: the project's wire contract.

Topic names and QoS (:mod:`.topics`), codecs between standard ROS 2 messages and numpy
(:mod:`.codecs`), the ROS environment (:mod:`.ros_env`) and MCAP bag I/O (:mod:`.bag`).
Every node, the recorder and the bag reader use this package and nothing else to talk.
"""
from .errors import ContractError

__all__ = ["ContractError"]
