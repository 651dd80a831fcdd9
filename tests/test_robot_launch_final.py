"""The launcher waits (bounded) for an exited node's final counters before writing summary.json:
the bridge's ``robot`` section once came out empty because its last status was still in flight."""
from __future__ import annotations

from types import SimpleNamespace

from sm_learner.experiment.launch import NODE_NAMES, Observed, await_final_counters


def proc(name: str, returncode):
    return SimpleNamespace(name=name, popen=SimpleNamespace(returncode=returncode))


def test_waits_for_the_final_counters_of_a_node_that_exited():
    obs = Observed()
    bridge = NODE_NAMES["robot"]
    obs.diagnostics[bridge] = {"samples_ok": 3.0, "final": 0.0}
    calls = []

    def idle():                      # the bridge's last status arrives on the third spin
        calls.append(1)
        if len(calls) == 3:
            obs.diagnostics[bridge] = {"samples_ok": 7.0, "final": 1.0}
    assert await_final_counters([proc("robot", 3), proc("learner", None)], obs, idle, timeout=30) == []
    assert len(calls) == 3 and obs.diagnostics[bridge]["samples_ok"] == 7.0


def test_the_wait_is_bounded_and_names_what_never_came():
    obs = Observed()
    missing = await_final_counters([proc("robot", 0), proc("explorer", -9)], obs, lambda: None, timeout=0.2)
    assert missing == [NODE_NAMES["robot"]]          # a node killed by a signal is not waited for
