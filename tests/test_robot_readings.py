"""What the pairing core takes in before it pairs: scan rays and images as sensations, the robot
config's checks (fields, the probe grid, the settle timeout against the longest move, ray policies)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from robot_cases import NAMES, config
from sm_sim.robot import RobotConfigError, clean_ranges, image_sensation, robot_config_from_dict


def test_clean_ranges_and_images():
    r = clean_ranges([1.0, np.inf, -np.inf, np.nan], range_max=8.0)
    assert r[0] == 1 and r[1] == 8 and r[2] == 0 and np.isnan(r[3])
    assert clean_ranges([np.inf], 8.0, no_return=5.0)[0] == 5
    rgb = image_sensation(1, 2, "rgb8", 6, bytes([255, 0, 0, 0, 0, 255]))
    np.testing.assert_allclose(rgb, [1, 0, 0, 0, 0, 1])
    bgr = image_sensation(1, 2, "bgr8", 6, bytes([255, 0, 0, 0, 0, 255]))
    np.testing.assert_allclose(bgr, [0, 0, 1, 1, 0, 0])
    np.testing.assert_allclose(image_sensation(1, 2, "mono8", 2, bytes([0, 255])), [0, 1])
    f = np.array([0.1, 0.2, 0.3], "<f4")
    np.testing.assert_array_equal(image_sensation(1, 1, "32FC3", 12, f.tobytes()), f)
    with pytest.raises(ValueError, match="encoding='rgba8'"):
        image_sensation(1, 1, "rgba8", 4, bytes(4))
    with pytest.raises(ValueError, match="data=5 bytes"):
        image_sensation(1, 2, "rgb8", 6, bytes(5))


_RAY = st.one_of(st.floats(-2.0, 30.0, width=32), st.sampled_from([np.inf, -np.inf, np.nan, 0.0, 0.5, 20.0]))


@settings(max_examples=300, deadline=None)
@given(st.lists(_RAY, min_size=1, max_size=12), st.sampled_from([0.0, 0.5, -1.0]), st.sampled_from([20.0, 0.0, 8.0]),
       st.sampled_from([None, 5.0]), st.sampled_from(["reject", "zero", "no_return", "min", "keep"]))
def test_clean_ranges_takes_its_shortcut_only_where_the_rules_change_nothing(rays, range_min, range_max, no_return, action):
    """clean_ranges returns a scan whose every ray is finite and within [range_min, range_max] as it
    is (the offline pairing's common case, without the per-rule passes): the rules applied one by
    one to the same scan give the same values, bit for bit, NaN where they leave NaN."""
    from sm_sim.robot.readings import _ray_policy
    policy = {"nan": "reject" if action in ("no_return", "keep") else action, "below_min": action, "above_max": action}
    fast = clean_ranges(rays, range_max, no_return, range_min, policy)
    slow = _ray_policy(np.asarray(rays, np.float32).copy(), range_max, no_return, range_min, policy)
    assert fast.dtype == np.float32 and fast.tobytes() == slow.tobytes(), (rays, fast, slow)


@pytest.mark.parametrize("path, value, match", [
    (("joints", "low"), [0.0], "joints.low"),
    (("joints", "high"), [-2.0, 1.0], r"joints.high\[0\]"),
    (("command", "type"), "effort", "command.type='effort'"),
    (("sensation", "size"), 0, "sensation.size=0"),
    (("settle", "timeout"), -1, "settle.timeout=-1"),
    (("settle", "position_tolerance"), [0.1, float("nan")], r"position_tolerance\[1\]"),
])
def test_config_errors_name_the_field_and_value(path, value, match):
    d = {"joints": {"names": NAMES, "low": [-1.0, -1.0], "high": [1.0, 1.0], "max_velocity": 10.0},
         "command": {"topic": "/c", "time_from_start": 0.1}, "sensation": {"topic": "/scan", "size": 3}}
    d.setdefault(path[0], {})[path[1]] = value
    with pytest.raises(RobotConfigError, match=match):
        robot_config_from_dict(d)
    with pytest.raises(RobotConfigError, match="colour"):
        robot_config_from_dict({**d, "colour": 1})


def test_probe_grid_is_regular_and_strictly_inside_the_limits():
    cfg = config(probe={"per_joint": 4})
    g = cfg.probe_grid()
    assert g.shape == (16, 2) and np.all(g > -1) and np.all(g < 1)
    np.testing.assert_allclose(sorted(set(g[:, 0])), [-0.75, -0.25, 0.25, 0.75])


def test_settle_timeout_shorter_than_the_longest_move_is_refused():
    joints = {"names": NAMES, "low": [-3.14, -1.0], "high": [3.14, 1.0], "max_velocity": [0.5, 1.0]}
    with pytest.raises(RobotConfigError, match=r"settle.timeout=2.0: is shorter than the longest move \(23.6 s for j1"):
        config(joints=joints, settle={"timeout": 2.0})
    ok = config(joints=joints, settle={"timeout": 30.0})       # 1.875 * 6.28 / 0.5 = 23.55 s
    assert ok.longest_move()[1] == 0 and 23 < ok.longest_move()[0] < 24
    assert config(joints=joints, command={"max_step": 0.5}, settle={"timeout": 2.0}).longest_move()[0] < 2
    with pytest.raises(RobotConfigError, match="joints.max_velocity=None: is required"):
        robot_config_from_dict({"joints": {"names": NAMES, "low": [-1.0, -1.0], "high": [1.0, 1.0]},
                                "command": {"topic": "/c"}, "sensation": {"topic": "/s", "size": 3}})


def test_invalid_ray_policy():
    raw = [np.nan, 0.05, 1.0, 12.0, np.inf, -np.inf]
    r = clean_ranges(raw, range_max=8.0, range_min=0.1)           # default: NaN and below range_min reject
    assert np.isnan(r[0]) and np.isnan(r[1]) and r[2] == 1 and r[3] == 8 and r[4] == 8 and r[5] == 0
    r = clean_ranges(raw, 8.0, no_return=9.0, range_min=0.1,
                     policy={"nan": "no_return", "below_min": "min", "above_max": "reject"})
    assert r[0] == 9 and r[1] == np.float32(0.1) and np.isnan(r[3]) and r[4] == 9
    r = clean_ranges(raw, 8.0, range_min=0.1, policy={"nan": "zero", "below_min": "keep", "above_max": "keep"})
    assert r[0] == 0 and r[1] == np.float32(0.05) and r[3] == 12
    cfg = config(sensation={"invalid_rays": {"nan": "zero"}})
    assert cfg.invalid_rays == {"nan": "zero", "below_min": "reject", "above_max": "no_return"}
    with pytest.raises(RobotConfigError, match="sensation.invalid_rays.nan='min'"):
        config(sensation={"invalid_rays": {"nan": "min"}})
