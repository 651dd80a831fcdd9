"""The explorer's look at the controller behind the command topic, over the ROS graph.

For every node subscribed to the command topic (other than this stack's own) it asks the standard
``get_parameters`` service for each of :data:`~sm_sim.robot.controller.CONTROLLER_PARAMETERS` in
a request of its own (rclcpp and rclpy answer a request that names any undeclared parameter with
an empty list, so one combined request told nothing about a real controller), and, where the node
offers the standard lifecycle ``get_state`` service, its state. The verdict is
:func:`sm_sim.robot.controller.check_controller`'s. The wait for a controller that comes up late
starts at the first subscriber seen, not at the explorer's start, and lasts ``wait`` seconds.
"""
from __future__ import annotations

import time
from typing import Any, Optional, Sequence

from sm_sim.robot.controller import CONTROLLER_PARAMETERS, FIX_OFF, check_controller

OWN = {"sm_robot", "sm_recorder", "sm_explorer", "sm_launch", "sm_foxglove"}
LIFECYCLE_STATES = {0: "unknown", 1: "unconfigured", 2: "inactive", 3: "active", 4: "finalized"}
SERVICES_SETTLE_S = 0.5   # a candidate's service list must hold still this long before it is asked


def parameter_value(response: Any) -> Any:
    """The one value of a one-name GetParameters answer: a string, a list of strings, or None
    (undeclared: the list is empty; or another type)."""
    from rcl_interfaces.msg import ParameterType
    if not response.values:
        return None
    v = response.values[0]
    if v.type == ParameterType.PARAMETER_STRING_ARRAY:
        return list(v.string_array_value)
    if v.type == ParameterType.PARAMETER_STRING:
        return v.string_value
    return None


class ControllerCheck:
    """:meth:`poll` returns None while waiting, '' when a fitting controller answered, else why the
    arm must not be commanded. :meth:`restart` asks again (after a pause: the controller may have
    been switched meanwhile)."""

    def __init__(self, node: Any, topic: str, joint_names: Sequence[str], command_type: str,
                 wait: float = 10.0) -> None:
        self.node, self.topic, self.joints, self.type, self.wait = node, topic, list(joint_names), command_type, wait
        self.clients: list = []
        self.restart()

    def restart(self) -> None:
        for client in self.clients:
            self.node.destroy_client(client)
        self.clients = []
        self._param_clients: dict[str, Any] = {}
        self._state_clients: dict[str, Any] = {}
        self.first_seen: Optional[float] = None
        self.pending: dict[str, dict[str, Any]] = {}
        self.answers: dict[str, str] = {}
        self.controller: Optional[str] = None
        self._services: dict[str, tuple[set, float]] = {}   # each candidate's services, since when

    def _candidates(self) -> list[tuple[str, str, str]]:
        out = []
        for info in self.node.get_subscriptions_info_by_topic(self.topic):
            if info.node_name in OWN or info.node_name == self.node.get_name():
                continue
            ns = info.node_namespace.rstrip("/")
            out.append((f"{ns}/{info.node_name}", info.node_name, info.node_namespace))
        return out

    def _ask(self, full: str, name: str, namespace: str) -> None:
        from lifecycle_msgs.srv import GetState
        from rcl_interfaces.srv import GetParameters
        client = self._param_clients.get(full)
        if client is None:
            client = self._param_clients[full] = self.node.create_client(GetParameters, f"{full}/get_parameters")
            self.clients.append(client)
        if not client.service_is_ready():
            return           # asked again at the next poll (the service may still be discovered)
        # a node's services are discovered one by one: ask once its list has held still for
        # SERVICES_SETTLE_S, so a lifecycle get_state discovered after get_parameters is not missed
        services = {s for s, _ in self.node.get_service_names_and_types_by_node(name, namespace)}
        seen = self._services.get(full)
        if seen is None or seen[0] != services:
            self._services[full] = (services, time.monotonic())
            return
        if time.monotonic() - seen[1] < SERVICES_SETTLE_S:
            return
        state = None
        if f"{full}/get_state" in services:
            state = self._state_clients.get(full)
            if state is None:
                state = self._state_clients[full] = self.node.create_client(GetState, f"{full}/get_state")
                self.clients.append(state)
            if not state.service_is_ready():
                return       # it is there but not matched yet: ask again at the next poll
        futures = {p: client.call_async(GetParameters.Request(names=[p])) for p in CONTROLLER_PARAMETERS}
        if state is not None:
            futures["state"] = state.call_async(GetState.Request())
        self.pending[full] = futures

    def poll(self) -> Optional[str]:
        now = time.monotonic()
        candidates = self._candidates()
        if candidates and self.first_seen is None:
            self.first_seen = now
        for full, name, namespace in candidates:
            if full not in self.pending and full not in self.answers:
                self._ask(full, name, namespace)
        for full, futures in self.pending.items():
            if full in self.answers or not all(f.done() for f in futures.values()):
                continue
            try:
                values = {p: parameter_value(f.result()) for p, f in futures.items() if p != "state"}
                state = futures.get("state")
                state = LIFECYCLE_STATES.get(state.result().current_state.id, "unknown") if state else None
            except Exception as exc:  # noqa: BLE001 - a node whose services fail: not a controller
                self.answers[full] = f"no parameters ({exc})"
                continue
            if not values.get("joints"):
                self.answers[full] = "no 'joints' parameter"
                continue
            self.controller = full
            interfaces = values.get("command_interfaces")
            return check_controller(full, values["joints"], interfaces if isinstance(interfaces, list) else None,
                                    values.get("interface_name") if isinstance(values.get("interface_name"), str) else None,
                                    self.joints, self.type, values.get("interpolation_method"), state)
        if self.first_seen is None or now - self.first_seen < self.wait:
            return None
        subs = [f for f, _, _ in candidates]
        return (f"no ros2_control controller answered among the subscribers of {self.topic} ({subs}; answers "
                f"{self.answers or 'none'}) within {self.wait:g} s of the first: check the controller is loaded "
                f"and active (or raise explorer.controller_wait), or for an arm without ros2_control set {FIX_OFF}")
