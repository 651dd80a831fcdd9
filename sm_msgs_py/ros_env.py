"""The ROS 2 environment in one place: library path, discovery range, private domains.

Every entry point calls :func:`configure` before ``rclpy.init``; launchers and tests pass
:func:`child_env` to the processes they start. Nothing here imports rclpy.

* Library path: the PyPI wheels keep their shared objects in ``site-packages/ros_*.libs``.
  The ``ros-wheels-bootstrapper`` wheel installs a ``.pth`` hook that re-executes Python
  with those folders on ``LD_LIBRARY_PATH``, so any interpreter of the venv (console
  scripts, ``python -m``, pytest, subprocesses) can import rclpy without sourcing anything.
  :func:`ros_library_path` computes the same list for callers that build an environment.
* Discovery: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the user opens it up with
  ``SM_DISCOVERY=SUBNET`` (or sets ``ROS_AUTOMATIC_DISCOVERY_RANGE`` explicitly). While it is
  LOCALHOST a Fast DDS profile restricts every socket to 127.0.0.1 and shared memory (and
  sets a 200 ms writer heartbeat).
* Domains: :func:`claim_domain_id` takes a free ROS_DOMAIN_ID under a lock file, so two runs
  on one machine never see each other.
* Parent binding: a launcher starts its nodes with ``SM_PARENT_PID`` in their environment and
  no ``preexec_fn`` (Python runs that between fork and exec, where the launcher's DDS threads
  can deadlock it); each node calls :func:`bind_to_parent` itself, before ``rclpy.init``.
"""
from __future__ import annotations

import atexit
import ctypes
import fcntl
import signal
import os
import sys
import tempfile
from pathlib import Path
from typing import IO, Mapping

PROFILE_FILE = Path(__file__).with_name("fastdds_localhost.xml")
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "OFF", "SYSTEM_DEFAULT")
# Domain ids 1..100 keep Fast DDS ports inside the usual range on Linux (0 is left to users).
DOMAIN_RANGE = range(1, 101)
_held_locks: list[IO[str]] = []


@atexit.register
def _release_locks() -> None:
    while _held_locks:
        _held_locks.pop().close()


def ros_library_path(env: Mapping[str, str] | None = None) -> str:
    """LD_LIBRARY_PATH with the wheels' library folders first (what the bootstrapper sets)."""
    env = os.environ if env is None else env
    site = Path(sys.prefix) / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    parts = [str(p) for p in sorted(site.glob("ros_*.libs")) if p.is_dir()]
    parts.append(str(Path(sys.prefix) / "lib"))
    for old in env.get("LD_LIBRARY_PATH", "").split(os.pathsep):
        if old and old not in parts:
            parts.append(old)
    return os.pathsep.join(parts)


def discovery_range(env: Mapping[str, str] | None = None) -> str:
    """The discovery range this process will use (LOCALHOST unless opened up)."""
    env = os.environ if env is None else env
    value = env.get("SM_DISCOVERY") or env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or "LOCALHOST"
    value = value.upper()
    if value not in DISCOVERY_RANGES:
        raise ValueError(f"SM_DISCOVERY={value!r}: must be one of {', '.join(DISCOVERY_RANGES)}")
    return value


def configure(env: dict[str, str] | None = None, domain_id: int | None = None) -> dict[str, str]:
    """Set the project's ROS defaults in ``env`` (``os.environ`` by default) and return it.

    Must run before ``rclpy.init`` in every process; explicit user settings win.
    """
    env = os.environ if env is None else env  # type: ignore[assignment]
    rng = discovery_range(env)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = rng
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if rng == "LOCALHOST":
        env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(PROFILE_FILE))
        env.setdefault("FASTDDS_DEFAULT_PROFILES_FILE", str(PROFILE_FILE))
    else:
        # Opened up (SUBNET): our loopback-only profile, inherited from a LOCALHOST parent (a test
        # run, a launcher), must not follow, or every socket would stay on 127.0.0.1. A user's own
        # profile stays.
        for var in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
            if env.get(var) == str(PROFILE_FILE):
                del env[var]
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env["LD_LIBRARY_PATH"] = ros_library_path(env)
    return env  # type: ignore[return-value]


PARENT_PID_VAR = "SM_PARENT_PID"


def bind_to_parent(env: Mapping[str, str] | None = None) -> None:
    """SIGTERM this process when the launcher that started it dies (``SM_PARENT_PID``).

    Called by the node itself before ``rclpy.init`` (no DDS thread yet); exits at once when
    the launcher is already gone. No-op without the variable or off Linux.
    """
    env = os.environ if env is None else env
    value = env.get(PARENT_PID_VAR, "")
    if not value.isdigit():
        return
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != int(value):  # the parent died before the prctl: nobody will signal us
        raise SystemExit(f"launcher (pid {value}) is gone; not starting")


def claim_domain_id(lock_dir: str | None = None) -> int:
    """Take a ROS_DOMAIN_ID no other live run on this machine holds; held until exit."""
    lock_dir = lock_dir or os.path.join(tempfile.gettempdir(), "sm_ros_domains")
    os.makedirs(lock_dir, exist_ok=True)
    start = os.getpid() % len(DOMAIN_RANGE)
    for k in range(len(DOMAIN_RANGE)):
        domain = DOMAIN_RANGE[(start + k) % len(DOMAIN_RANGE)]
        handle = open(os.path.join(lock_dir, f"domain_{domain}.lock"), "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        handle.write(str(os.getpid()))
        handle.flush()
        _held_locks.append(handle)
        return domain
    raise RuntimeError(f"no free ROS_DOMAIN_ID in {DOMAIN_RANGE.start}..{DOMAIN_RANGE.stop - 1}")


def child_env(domain_id: int | None = None, extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for a process a launcher or a test starts: project defaults, given domain."""
    env = dict(os.environ)
    configure(env, domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    if extra:
        env.update(extra)
    return env
