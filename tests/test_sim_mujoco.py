"""The 3-D MuJoCo arm world: sensations against a naive per-sample MuJoCo loop, invariance to the
redundant joint, the room's translation, seeding, bad parameters, the model's dynamics and a short
learner run (MMT beats MTM)."""
import json
import math
import sys

import numpy as np
import pytest

pytest.importorskip("mujoco")

from sm_sim import Exploration, SimConfigError, make_world  # noqa: E402


def ik(world, yaw, r, z, phi, elbow):
    """Joint angles putting the tip at base-frame (r cos yaw, r sin yaw, z) with the last link at pitch
    phi, elbow up (+1) or down (-1); None when out of reach or of the joint limits."""
    L1, L2, L3 = world.segment_lengths
    wr, wz = r - L3 * math.cos(phi), z - L3 * math.sin(phi)
    c = (wr * wr + wz * wz - L1 * L1 - L2 * L2) / (2 * L1 * L2)
    if abs(c) > 1:
        return None
    a3 = elbow * math.acos(c)
    a2 = math.atan2(wz, wr) - math.atan2(L2 * math.sin(a3), L1 + L2 * math.cos(a3))
    m = np.array([yaw, a2, a3, phi - a2 - a3])
    m[1:] = (m[1:] + math.pi) % (2 * math.pi) - math.pi
    if np.any(m < world.motor_low) or np.any(m > world.motor_high):
        return None
    return m


def redundant_pairs(world, n, seed=0):
    """Pairs of different joint states reaching the same tip (other last-link pitch or elbow)."""
    rng = np.random.default_rng(seed)
    pairs = []
    while len(pairs) < n:
        yaw = rng.uniform(-math.pi, math.pi)
        r, z = rng.uniform(0.2, 0.8), rng.uniform(-0.5, 0.5)
        phi = rng.uniform(-1.5, 1.5)
        a = ik(world, yaw, r, z, phi, +1)
        b = ik(world, yaw, r, z, phi + rng.uniform(0.3, 1.0), rng.choice([-1, 1]))
        if a is not None and b is not None:
            pairs.append((a, b))
    return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])


def test_kinematics_match_mujoco():
    """The vectorised forward kinematics are MuJoCo's: tip site position and orientation."""
    import mujoco
    w = make_world("mujoco_arm", 0)
    assert w.n_motors == 4 and w.joint_names == ["joint1", "joint2", "joint3", "joint4"]
    m = w.sample_motor(np.random.default_rng(1), 100)
    p, rot = w.sensor_position(m), w.tip_rotation(m)
    d = mujoco.MjData(w.model)
    for i in range(len(m)):
        d.qpos[:] = m[i]
        mujoco.mj_kinematics(w.model, d)
        np.testing.assert_allclose(d.site_xpos[w.tip_site] - w.base, p[i], atol=1e-12)
        np.testing.assert_allclose(d.site_xmat[w.tip_site].reshape(3, 3), rot[i], atol=1e-12)
    np.testing.assert_allclose(w.sensor_position(np.zeros(4)), [[1.0, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(w.sensor_position([math.pi / 2, math.pi / 2, 0, 0]), [[0.0, 0.0, 1.0]], atol=1e-12)


@pytest.mark.parametrize("ray_frame", ["base", "tip"])
def test_sensation_equals_naive_mujoco_loop(ray_frame):
    """The batched path (numpy kinematics, one mj_multiRay per sample on one MjData, room moved by
    shifting the sensor) equals mj_forward + one mj_ray per ray with the room's mocap body moved."""
    w = make_world("mujoco_arm", 3, ray_frame=ray_frame)
    rng = np.random.default_rng(5)
    m = w.sample_motor(rng, 300)
    t = w.sample_translation(rng, 300)
    s, v = w.sense(m, t)
    s_ref, v_ref = w.naive_sense(m, t)
    assert np.array_equal(v, v_ref) and 0.1 < v.mean() < 0.9        # many samples leave the room (translations up to the room width)
    np.testing.assert_allclose(s[v], s_ref[v], atol=1e-5)
    assert s.dtype == np.float32 and np.all(np.isnan(s[~v]))
    assert np.all((s[v] > 0) & (s[v] <= w.max_range))


def test_empty_room_readings_are_analytic():
    """With no object each reading is the distance from q to the room's box along the ray."""
    w = make_world("mujoco_arm", 0, objects=[])
    rng = np.random.default_rng(2)
    m = w.sample_motor(rng, 50)
    t = rng.uniform(-0.5, 0.5, (50, 2))
    s, v = w.sense(m, t)
    assert v.all()
    q = w.base + w.sensor_position(m)
    q[:, :2] -= t
    lo, hi = np.array([-2.0, -2.0, 0.0]), np.array([2.0, 2.0, 3.0])
    d = w.ray_dirs
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.where(d[None] > 0, (hi - q[:, None, :]) / d[None], (lo - q[:, None, :]) / d[None])
    ts = np.where(d[None] != 0, ts, np.inf)
    np.testing.assert_allclose(s, ts.min(axis=2), atol=1e-5)


def test_redundant_joints_reaching_one_tip_give_one_sensation():
    w = make_world("mujoco_arm", 4)
    a, b = redundant_pairs(w, 40)
    np.testing.assert_allclose(w.sensor_position(a), w.sensor_position(b), atol=1e-9)
    assert np.abs(a - b).max(axis=1).min() > 0.1                       # really different joint states
    t = np.random.default_rng(0).uniform(-0.3, 0.3, (len(a), 2))
    sa, va = w.sense(a, t)
    sb, vb = w.sense(b, t)
    assert np.array_equal(va, vb) and va.sum() > 20
    np.testing.assert_allclose(sa[va], sb[va], atol=1e-5)
    # rays turning with the last link break the invariance: the redundant joint changes the reading
    wt = make_world("mujoco_arm", 4, ray_frame="tip")
    ta, _ = wt.sense(a, t)
    tb, _ = wt.sense(b, t)
    assert np.abs(ta[va] - tb[va]).max(axis=1).min() > 1e-3


def test_translation_moves_the_room_as_a_body():
    """Moving the room by t reads what the sensor reads at p - t in the unmoved room, and the naive
    loop (mocap body moved) agrees; translations are horizontal and change the walls' readings."""
    w = make_world("mujoco_arm", 6)
    rng = np.random.default_rng(3)
    rows = []
    while len(rows) < 30:
        yaw, r, z, phi = rng.uniform(-math.pi, math.pi), rng.uniform(0.2, 0.7), rng.uniform(-0.4, 0.4), 0.0
        m = ik(w, yaw, r, z, phi, 1)
        t = rng.uniform(-0.15, 0.15, 2)
        tip = np.array([r * math.cos(yaw), r * math.sin(yaw), z]) - np.array([*t, 0.0])
        m2 = ik(w, math.atan2(tip[1], tip[0]), math.hypot(tip[0], tip[1]), tip[2], phi, 1)
        if m is not None and m2 is not None:
            rows.append((m, t, m2))
    m = np.array([x[0] for x in rows])
    t = np.array([x[1] for x in rows])
    m2 = np.array([x[2] for x in rows])
    np.testing.assert_allclose(w.sensor_position(m2), w.sensor_position(m) - np.hstack([t, np.zeros((30, 1))]),
                               atol=1e-9)
    s, v = w.sense(m, t)
    s0, v0 = w.sense(m2, np.zeros((30, 2)))
    assert v.all() and v0.all()
    np.testing.assert_allclose(s, s0, atol=1e-5)
    s_ref, _ = w.naive_sense(m, t)
    np.testing.assert_allclose(s, s_ref, atol=1e-5)
    # a translation changes the reading (the same joints see a moved room), and is 2-D
    s_far, _ = w.sense(m, t + 0.5)
    assert np.abs(s_far - s).max(axis=1).min() > 1e-3
    with pytest.raises(SimConfigError, match=r"^translation="):
        w.sense(m, np.zeros((30, 3)))


def test_reach_sphere_clear_and_probe_grid():
    """No object is built on the arm: every probe state is valid in the unmoved room (MM discards
    nothing), the probe grid is regular in joint space and p is 3-D, inside the reach sphere."""
    for seed in range(8):
        w = make_world("mujoco_arm", seed)
        assert 3 <= len(w.objects) <= 8
        for o in w.objects:
            rb = w._extents(o["kind"], o["size"])[2]
            assert np.linalg.norm(np.array(o["center"]) - w.base) > w.reach + rb
        g, p = w.probe_grid()
        assert g.shape == (6 ** 4, 4) and p.shape == (6 ** 4, 3)
        assert w.sense(g, np.zeros((len(g), 2)))[1].all()
    assert np.all(np.linalg.norm(p, axis=1) <= w.reach + 1e-12)
    assert sorted(set(g[:, 0])) == pytest.approx(-math.pi + 2 * math.pi * np.arange(6) / 6)
    assert sorted(set(g[:, 1])) == pytest.approx(-math.pi / 2 + math.pi * (np.arange(6) + 0.5) / 6)
    assert g.min(axis=0).tolist() >= w.motor_low.tolist() and np.all(g <= w.motor_high)
    b = Exploration(w, "MM", 0).collect(500)
    assert b.discarded == 0


def test_collect_counts_discards_and_never_returns_nan():
    w = make_world("mujoco_arm", 11)
    e = Exploration(w, "MTM", 11)
    b = e.collect(2000)
    assert len(b) == 2000 and b.attempted == 2000 + b.discarded and b.discarded > 0
    for a in (b.m_t, b.s_t, b.m_t1, b.s_t1):
        assert a.dtype == np.float32 and np.all(np.isfinite(a))
    assert b.s_t.shape == (2000, 16) and b.translation_t.shape == (2000, 2)


def test_seeding_reproducible_and_seeds_redraw_the_room():
    a, b = make_world("mujoco_arm", 42), make_world("mujoco_arm", 42)
    assert a.mjcf == b.mjcf
    assert json.dumps(a.describe(), sort_keys=True) == json.dumps(b.describe(), sort_keys=True)
    for regime in ("MTM", "MM", "MMT"):
        x = Exploration(a, regime, 42).collect(300)
        y = Exploration(b, regime, 42).collect(300)
        for f in ("m_t", "s_t", "m_t1", "s_t1", "translation_t", "translation_t1"):
            assert np.array_equal(getattr(x, f), getattr(y, f)), f
    c = make_world("mujoco_arm", 43)
    assert c.objects != a.objects and c.mjcf != a.mjcf
    d = json.loads(json.dumps(a.describe()))
    assert d["world"] == "mujoco_arm" and d["sensation_kind"] == "distance" and d["sensation_size"] == 16
    assert len(d["joint_names"]) == len(d["motor_low"]) == 4 and d["ray_frame"] == "base"


def test_model_is_a_robot_with_dynamics():
    """Position actuators with gains and torque limits, gravity and damping: the arm settles near a
    commanded pose, sagging under gravity, and the actuators clip at their limits."""
    import mujoco
    w = make_world("mujoco_arm", 0)
    mdl = w.model
    assert mdl.nu == 4 and np.allclose(mdl.opt.gravity, [0, 0, -9.81])
    assert np.all(mdl.actuator_gainprm[:, 0] > 0) and np.all(mdl.actuator_forcelimited)
    np.testing.assert_allclose(mdl.actuator_ctrlrange, np.stack([w.motor_low, w.motor_high], 1))
    np.testing.assert_allclose(mdl.jnt_range, np.stack([w.motor_low, w.motor_high], 1))
    d = mujoco.MjData(mdl)
    target = np.array([0.5, 0.0, 0.0, 0.0])        # stretched out horizontally: the worst sag
    d.ctrl[:] = target
    peak = 0.0
    for _ in range(int(2.0 / mdl.opt.timestep)):
        mujoco.mj_step(mdl, d)
        peak = max(peak, d.qpos[0])
    err = d.qpos - target
    assert peak > target[0] + 0.01                  # under-damped yaw: overshoots
    assert -0.15 < err[1] < -0.01                   # the shoulder sags under gravity
    assert np.abs(err).max() < 0.15 and np.abs(d.qvel).max() < 0.05


@pytest.mark.parametrize("params, key", [
    ({"n_rays": 0}, "n_rays"),
    ({"room_size": (4.0, 4.0)}, "room_size"),
    ({"room_size": (4.0, -1.0, 3.0)}, "room_size"),
    ({"segment_lengths": (0.5, 0.5)}, "segment_lengths"),
    ({"segment_lengths": (0.5, 0.0, 0.5)}, "segment_lengths"),
    ({"segment_lengths": (1.0, 1.0, 1.0)}, "segment_lengths"),
    ({"base_height": 0.5}, "base_height"),
    ({"ray_frame": "camera"}, "ray_frame"),
    ({"max_range": 0.0}, "max_range"),
    ({"n_objects": (5, 2)}, "n_objects"),
    ({"object_size": (0.0, 0.3)}, "object_size"),
    ({"object_size": (0.1, 2.0)}, "object_size"),
    ({"translation_amplitude": float("nan")}, "translation_amplitude"),
    ({"clear_reach": "yes"}, "clear_reach"),
    ({"probe_points": 0}, "probe_points"),
    ({"objects": [{"kind": "cone", "center": (1, 1, 1), "size": 0.2}]}, "objects[0].kind"),
    ({"objects": [{"kind": "box", "center": (1, 1), "size": 0.2}]}, "objects[0].center"),
    ({"bogus": 1}, "bogus"),
])
def test_bad_parameters_named(params, key):
    with pytest.raises(SimConfigError) as ei:
        make_world("mujoco_arm", 0, **params)
    assert str(ei.value).startswith(f"{key}=")


def test_bad_motor_commands_named():
    w = make_world("mujoco_arm", 0)
    for bad in ([0.0, 0.0, 0.0], [0.0, 3.0, 0.0, 0.0], [0.0, float("nan"), 0.0, 0.0]):
        with pytest.raises(SimConfigError, match=r"^motor="):
            w.sense(np.array([bad]), np.zeros((1, 2)))


def test_missing_mujoco_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)       # import mujoco -> ImportError
    with pytest.raises(ImportError, match=r"sensorimotor-space\[mujoco\]"):
        make_world("mujoco_arm", 0)
    make_world("arm", 0)                                   # the other worlds need no MuJoCo


def test_mmt_beats_mtm_in_a_short_learner_run():
    """A short batched Trainer run (dim_H 3): exploring with spatiotemporal consistency (MMT) gives a
    representation closer to the tip's 3-D position than moving the room at every step (MTM)."""
    torch = pytest.importorskip("torch")
    from sm_learner import TrainConfig, Trainer, TransitionData
    torch.set_num_threads(1)
    w = make_world("mujoco_arm", 0)
    g, p = w.probe_grid()
    data = [TransitionData.from_batch(Exploration(w, r, i).collect(20_000)) for i, r in enumerate(("MTM", "MMT"))]
    steps = 1500
    tr = Trainer(TrainConfig(lr_decay_steps=steps, max_steps=steps, seed=7, eval_every=steps), 4, 16, members=2)
    tr.fit_normalization(data)
    tr.train(data, steps, progress=False)
    q = [e["Q_p"] for e in tr.evaluate(np.stack([g, g]), np.stack([p, p]))]
    print(f"\nQ_p MTM {q[0]:.4f}  MMT {q[1]:.4f}")
    assert q[1] < 0.7 * q[0], q


def test_bench_quick_runs():
    import subprocess
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, str(root / "scripts" / "bench_mujoco.py"), "--quick"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "naive sens/s" in r.stdout and "load average" in r.stdout and "MISMATCH" not in r.stderr


def test_h_against_p_figure_quick(tmp_path):
    """scripts/plot_mujoco_arm_hp.py --quick: one MMT trial, a PNG of h and p in 3-D, Q_p printed."""
    import subprocess
    from pathlib import Path
    pytest.importorskip("torch")
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "hp.png"
    r = subprocess.run([sys.executable, str(root / "scripts" / "plot_mujoco_arm_hp.py"), "--quick", "--out", str(out)],
                       capture_output=True, text=True, timeout=300, cwd=root)
    assert r.returncode == 0, r.stderr[-2000:]
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "Q_p 0." in r.stdout, r.stdout
    bad = subprocess.run([sys.executable, str(root / "scripts" / "plot_mujoco_arm_hp.py"), "--steps", "-1"],
                         capture_output=True, text=True, timeout=120, cwd=root)
    assert bad.returncode == 2 and "--steps=-1" in bad.stderr, bad.stderr


# -- the model as a robot with dynamics (sm_sim.worlds.mujoco_robot, no ROS) ----------------------
def test_trajectory_reference_interpolates_like_the_controllers():
    from sm_sim.worlds.mujoco_robot import TrajectoryReference
    ref = TrajectoryReference(np.zeros(2))
    ref.command(1.0, [(0.5, [1.0, -1.0], None), (1.5, [1.0, 1.0], None)])       # positions only: linear
    np.testing.assert_allclose(ref.state(1.25)[0], [0.5, -0.5])
    np.testing.assert_allclose(ref.state(1.25)[1], [2.0, -2.0])
    np.testing.assert_allclose(ref.state(2.0)[0], [1.0, 0.0])
    np.testing.assert_allclose(ref.state(9.0)[0], [1.0, 1.0])
    np.testing.assert_allclose(ref.state(9.0)[1], [0.0, 0.0])
    ref.command(2.0, [(1.0, [2.0, 0.0], [0.0, 0.0])])                           # from mid-segment, cubic
    p0, v0 = ref.state(2.0)
    np.testing.assert_allclose(p0, [1.0, 0.0])
    np.testing.assert_allclose(v0, [0.0, 2.0])                                   # starts at the reference's velocity
    np.testing.assert_allclose(ref.state(3.0 - 1e-9)[1], [0.0, 0.0], atol=1e-6)
    ref.command(5.0, [(0.0, [0.3, 0.3], None)])                                  # forward: a step
    np.testing.assert_allclose(ref.state(5.0)[0], [0.3, 0.3])
    with pytest.raises(SimConfigError, match=r"^points\[1\].time_from_start"):
        ref.command(6.0, [(0.5, [0, 0], None), (0.5, [1, 1], None)])


def test_robot_reads_what_the_world_senses_at_its_measured_joints():
    from sm_sim.worlds.mujoco_robot import MujocoArmRobot
    w = make_world("mujoco_arm", 2)
    robot = MujocoArmRobot(w)
    rng = np.random.default_rng(0)
    checked = 0
    for k in range(6):
        robot.set_translation(w.sample_translation(rng, 1)[0] * 0.3)
        robot.command(robot.time, [(0.4, w.sample_motor(rng, 1)[0], None)])
        for _ in range(3):
            robot.advance(robot.time + 0.15)                 # also mid-move, the arm still moving
            q, _ = robot.joint_state()
            if np.any(q < w.motor_low) or np.any(q > w.motor_high):
                continue                                     # overshot a (soft) joint limit
            np.testing.assert_allclose(robot.tip(), w.sensor_position(q)[0], atol=1e-12)
            s, ok = robot.scan()
            s_w, v_w = w.sense(q, robot.translation)
            assert ok == bool(v_w[0])
            if ok:
                checked += 1
                np.testing.assert_allclose(s, s_w[0], atol=1e-5)
    assert checked >= 10


def test_robot_settles_within_the_robot_config():
    """The shipped robot config is valid and its settle tolerances and timeout fit the robot's real
    settling under the bridge's moves (quintics as long as the config's limits make them)."""
    from pathlib import Path
    from sm_sim.robot.config import load_robot_config
    from sm_sim.worlds.mujoco_robot import settle_statistics
    cfg = load_robot_config(Path(__file__).resolve().parents[1] / "sm_sim/robot/mujoco_arm.yaml")
    w = make_world("mujoco_arm", 0)
    stats = settle_statistics(w, 12, cfg.move_duration, cfg.position_tolerance, cfg.velocity_threshold, seed=3)
    assert stats["settled_fraction"] == 1.0
    assert stats["settle_time"].max() + cfg.settle_time < cfg.settle_timeout
    assert stats["lag"].max() < 1.0                 # settled within 1 s of the move's end
    np.testing.assert_allclose(cfg.low, w.motor_low, atol=1e-6)
    np.testing.assert_allclose(cfg.high, w.motor_high, atol=1e-6)
    assert cfg.joint_names == tuple(w.joint_names) and cfg.sensation_size == w.n_rays
    assert cfg.ground_truth.dims == 3 and cfg.probe_per_joint == w.probe_points
    # gravity sags the arm by more than the yaw's tolerance; compensation removes the sag
    sag = settle_statistics(w, 6, 0.5, 1e-9, 1e9, seed=4, horizon=1.5)["final_error"]
    flat = settle_statistics(w, 6, 0.5, 1e-9, 1e9, seed=4, horizon=1.5, gravity_compensation=True)["final_error"]
    assert sag[:, 1].max() > 0.005 and flat[:, 1:].max() < 0.3 * sag[:, 1:].max()


def test_trajectory_reference_quintic_rest_to_rest():
    """What the bridge sends (one point with zero velocities and accelerations): a smooth quintic."""
    from sm_sim.worlds.mujoco_robot import TrajectoryReference
    ref = TrajectoryReference(np.zeros(1))
    ref.command(0.0, [(2.0, [1.0], [0.0], [0.0])])
    np.testing.assert_allclose(ref.state(1.0)[0], [0.5])
    np.testing.assert_allclose(ref.state(1.0)[1], [1.875 / 2.0])                 # peak 1.875 d / T
    p, v, a = ref.state(1e-9, with_acceleration=True)
    assert abs(v[0]) < 1e-6 and abs(a[0]) < 1e-6
    np.testing.assert_allclose(ref.state(2.0 - 1e-9, with_acceleration=True)[1:], [[0.0], [0.0]], atol=1e-6)


def test_scene_markers_of_the_3d_room():
    """Marker specs for the simulator's picture: they encode, the tip is q = base + p - t, the rays
    end on the sensed distances, every object becomes triangles."""
    codecs = pytest.importorskip("sm_msgs_py.codecs")
    from sm_sim.worlds.mujoco_scene import mujoco_arm_scene
    w = make_world("mujoco_arm", 0)
    m, t = np.array([0.6, 0.5, -1.1, 0.4]), np.array([0.2, -0.1])
    s, v = w.sense(m, t)
    specs = mujoco_arm_scene(w, m, t, s[0])
    by_ns = {sp["ns"]: sp for sp in specs}
    q = w.base + w.sensor_position(m)[0] - np.array([*t, 0.0])
    np.testing.assert_allclose(by_ns["sensor"]["position"], q, atol=1e-12)
    ends = by_ns["rays"]["points"][1::2]
    np.testing.assert_allclose(np.linalg.norm(ends - q, axis=1), s[0], rtol=1e-6)
    assert len(by_ns["objects"]["points"]) % 3 == 0 and len(by_ns["objects"]["colors"]) == len(by_ns["objects"]["points"])
    msg = codecs.encode_markers(specs, "sm_world", 1)
    assert len(msg.markers) == len(specs) + 1
    # tip outside the room: no rays
    assert "rays" not in {sp["ns"] for sp in mujoco_arm_scene(w, np.zeros(4), np.array([-1.8, 0.0]))}
