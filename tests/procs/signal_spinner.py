"""A busy rclpy subscriber that is signalled at random instants: does any exception escape rclpy?

Usage: signal_spinner.py HANDLER DONE_FILE (it ends when DONE_FILE exists, or after 120 s). HANDLER is ``project`` (sm_msgs_py.signals, which only
counts) or ``raising`` (the old handlers' way: raise KeyboardInterrupt from the handler). It
publishes DiagnosticArrays to itself as fast as it can and spins; every exception that comes out
of ``spin_once`` is counted by type. Prints ``ready`` once messages flow, then one JSON line:
signals counted, messages taken, exceptions by type.
"""
import collections
import json
import os
import signal
import sys
import time

from sm_msgs_py import ros_env, signals

ros_env.configure(os.environ)

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402


def main() -> int:
    handler, done = sys.argv[1], sys.argv[2]
    counted = [0]
    if handler == "project":
        stop = signals.install(kill_after=None)
    else:
        def raising(_s, _f):
            counted[0] += 1
            raise KeyboardInterrupt
        signal.signal(signal.SIGINT, raising)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("signal_spinner")
    taken = [0]
    node.create_subscription(DiagnosticArray, "spin", lambda m: taken.__setitem__(0, taken[0] + 1), 1000)
    pub = node.create_publisher(DiagnosticArray, "spin", 1000)
    msg = DiagnosticArray(status=[DiagnosticStatus(name=f"s{j}", values=[
        KeyValue(key=f"k{i}", value=str(i)) for i in range(100)]) for j in range(5)])
    escaped: collections.Counter = collections.Counter()
    ready = False
    t_end = time.monotonic() + 120
    n = (lambda: stop.count) if handler == "project" else (lambda: counted[0])
    k = 0
    while True:
        try:
            k += 1
            if time.monotonic() > t_end or (k % 50 == 0 and os.path.exists(done)):
                break
            pub.publish(msg)
            pub.publish(msg)
            rclpy.spin_once(node, timeout_sec=0.01)
            if taken[0] and not ready:
                ready = True
                print("ready", flush=True)
        except BaseException as exc:  # noqa: BLE001 - counting what escapes is the point
            escaped[f"{type(exc).__name__}: {str(exc)[:60]}"] += 1
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    print(json.dumps({"signals": n(), "taken": taken[0], "escaped": dict(escaped)}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
