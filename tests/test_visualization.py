"""The visualization topics: the world, h and its projection, checked against the truth.

Pure parts (marker specs of the worlds, the PCA of h, the codecs) are tested directly. One short
launcher run on the arm world is recorded; its bag is read with an independent reader (mcap +
rosbags, decoding each message from the ros2msg schema text the bag carries, no rclpy) and every
picture is checked against what the bag also recorded: the arm's segment end points are the forward
kinematics of the joint state stamped like them, the ray lengths are that instant's LaserScan ranges,
each point cloud is a published encoding, and the projection markers give back the evaluator's Q_p.
"""
from __future__ import annotations

import json
from collections import defaultdict

import numpy as np
import pytest
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from visualization_msgs.msg import MarkerArray

from sm_msgs_py import ContractError, cdr, codecs, topics
from sm_learner.metrics import affine_projection, dissimilarities, pairwise_distances
from sm_learner.visual import encoding_points, position_colours, projection_markers
from sm_sim import make_world
from sm_sim.scene import arm_joints, scene
from sm_sim.worlds.arm import WALL_COLOURS
from proc_util import run_launch

SEED = 2


# ---------------------------------------------------------------------- pure parts
def test_discrete_scene_shows_grid_window_and_sensor_cell():
    w = make_world("discrete", 0)
    m, t = np.array([9.0, 4.0, 1.0]), np.array([8.0, 7.0])     # p = (3, 2)
    specs = {s["ns"]: s for s in scene(w, m, t)}
    g = w.grid_size
    grid = specs["grid"]
    assert len(grid["points"]) == g * g and grid["colors"].min() >= 0 and grid["colors"].max() <= 1
    # the cell colours follow the sensory table: same channel values, same colour
    i, j = grid["points"][:, 0].astype(int), grid["points"][:, 1].astype(int)
    order = np.argsort(w.table[i, j, 0])
    assert np.all(np.diff(grid["colors"][order, 0]) >= 0)
    window = {tuple(c) for c in specs["window"]["points"][:, :2].astype(int)}
    expected = {((a + 8) % g, (b + 7) % g) for a in range(w.window) for b in range(w.window)}
    assert window == expected                                      # wraps around the torus
    assert tuple(np.asarray(specs["sensor"]["position"][:2]).astype(int)) == ((3 + 8) % g, (2 + 7) % g)


def test_arm_scene_geometry_and_rays():
    w = make_world("arm", 0)
    rng = np.random.default_rng(1)
    for _ in range(20):
        m, t = w.sample_motor(rng, 1)[0], w.sample_translation(rng, 1)[0]
        joints = arm_joints(w, m, t)
        assert np.allclose(joints[0], -t) and np.allclose(joints[-1] - joints[0], w.sensor_position(m)[0])
        s, valid = w.sense(m, t)
        specs = {sp["ns"]: sp for sp in scene(w, m, t, s[0] if valid[0] else None)}
        assert ("rays" in specs) == bool(valid[0])
        if valid[0]:
            rays = specs["rays"]["points"][:, :2]
            assert np.allclose(rays[0::2], joints[-1])
            assert np.allclose(np.linalg.norm(rays[1::2] - rays[0::2], axis=1), s[0], atol=1e-5)
    walls = {sp["ns"]: sp for sp in scene(w, np.zeros(3), np.zeros(2))}["walls"]
    assert np.allclose(walls["colors"][0::2], WALL_COLOURS) and np.abs(walls["points"]).max() == w.half


def test_camera_rays_take_the_pixel_colours():
    w = make_world("arm_rgb", 0)
    m, t = np.zeros(3), np.zeros(2)
    s, valid = w.sense(m, t)
    assert valid[0]
    rays = {sp["ns"]: sp for sp in scene(w, m, t, s[0])}["rays"]
    assert np.allclose(rays["colors"][0::2, :3], s[0].reshape(-1, 3))


def test_encoding_points_raw_or_principal_components():
    rng = np.random.default_rng(0)
    h3 = rng.standard_normal((50, 3)).astype(np.float32)
    pts, pca = encoding_points(h3)
    assert not pca and np.array_equal(pts, h3)
    pts2, _ = encoding_points(h3[:, :2])
    assert np.array_equal(pts2[:, :2], h3[:, :2]) and not pts2[:, 2].any()
    # an encoding of rank 3 in 6-D: its three principal components keep every distance
    h6 = rng.standard_normal((50, 3)) @ rng.standard_normal((3, 6))
    pts6, pca6 = encoding_points(h6)
    assert pca6 and np.allclose(pairwise_distances(pts6), pairwise_distances(h6), atol=1e-4)
    # the sign convention makes the picture stable: the same h, negated, gives the same points
    assert np.allclose(encoding_points(-h6)[0], -pts6, atol=1e-4)
    assert np.allclose(encoding_points(h6 + 5.0)[0], pts6, atol=1e-4)


def test_projection_markers_give_back_q_p():
    rng = np.random.default_rng(3)
    p = rng.uniform(-3, 3, (64, 2))
    h = np.hstack([p @ rng.standard_normal((2, 3)), rng.standard_normal((64, 1)) * 0.3])
    specs, proj = projection_markers(h, p, "step 1")
    by = {s["ns"]: s for s in specs}
    assert np.array_equal(by["position"]["points"], p) and np.allclose(by["projection"]["points"], proj)
    lines = by["error"]["points"]
    assert np.allclose(lines[0::2], proj) and np.allclose(lines[1::2], p)
    assert np.isclose(q_p_of(proj, p), dissimilarities(h, p)["Q_p"], rtol=1e-12)


def test_codecs_round_trip_and_reject_bad_input():
    rng = np.random.default_rng(4)
    specs = [{"ns": "a", "type": "line_list", "points": rng.uniform(-1, 1, (6, 3)), "colors": rng.uniform(0, 1, (6, 4)),
              "scale": (0.1, 0, 0)}, {"ns": "b", "type": "text", "text": "hello", "position": (1, 2, 3)}]
    msg = deserialize_message(cdr.serialize(codecs.encode_markers(specs, "sm_world", 42)), MarkerArray)
    back = codecs.decode_markers(msg, "sm_world")
    assert [b["ns"] for b in back] == ["a", "b"] and back[0]["stamp_ns"] == 42
    assert np.array_equal(back[0]["points"], specs[0]["points"])
    assert np.array_equal(back[0]["colors"], specs[0]["colors"].astype(np.float32)) and back[1]["text"] == "hello"
    xyz, rgb = rng.standard_normal((9, 3)).astype(np.float32), rng.uniform(0, 1, (9, 3))
    x2, c2 = codecs.decode_point_cloud(codecs.encode_point_cloud(xyz, rgb, "sm_encoding", 7))
    assert np.array_equal(x2, xyz) and np.abs(c2 - rgb).max() <= 0.5 / 255 + 1e-7
    with pytest.raises(ContractError, match=r"markers\[0\].type"):
        codecs.encode_markers([{"type": "blob"}], "f", 0)
    with pytest.raises(ContractError, match=r"markers\[0\].colors"):
        codecs.encode_markers([{"type": "points", "points": np.zeros((2, 3)), "colors": np.full((2, 3), 2.0)}], "f", 0)
    with pytest.raises(ContractError, match="points"):
        codecs.encode_point_cloud(np.full((2, 3), np.nan), np.zeros((2, 3)), "f", 0)
    with pytest.raises(ContractError, match="frame_id"):
        codecs.decode_markers(msg, "elsewhere")


def q_p_of(projection: np.ndarray, p: np.ndarray) -> float:
    """Q_p by its definition (paper): mean |D(H->P) - D(P)| / max D(P)."""
    d_proj, d_p = pairwise_distances(projection), pairwise_distances(p)
    return float(np.abs(d_proj - d_p).mean() / d_p.max())


# ---------------------------------------------------------------------- one recorded run
@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One short arm run, its bag decoded independently: {topic: [(log_time, message)]}."""
    run_dir = tmp_path_factory.mktemp("visualization") / "run"
    out = run_launch(run_dir, "--world", "arm", "--seed", str(SEED), "--transitions", "3000", "--steps", "300",
                     "-p", "learner.eval_every=100", "-p", "learner.warmup=500", "-p", "simulator.markers_period=0.1",
                     "--status-period", "5",
                     # translations within ±6: a picture's translation is then one some valid pair
                     # was recorded under (at ±12 most blocks keep no pair at all)
                     "-p", "simulator.translation_amplitude=6", timeout=300)
    assert out.returncode == 0, out.tail()
    store = get_typestore(Stores.EMPTY)
    registered: set[str] = set()
    messages: dict[str, list] = defaultdict(list)
    with open(run_dir / "run_0.mcap", "rb") as f:  # the run folder is a rosbag2 bag folder
        for schema, channel, message in make_reader(f).iter_messages():
            if schema.name not in registered:
                store.register(get_types_from_msg(schema.data.decode(), schema.name))
                registered.add(schema.name)
            messages[channel.topic].append((message.log_time, store.deserialize_cdr(message.data, schema.name)))
    return {"messages": messages, "summary": json.loads((run_dir / "summary.json").read_text())}


def _ns(x) -> int:
    return int(x.sec) * 1_000_000_000 + int(x.nanosec)


def _markers(marker_array) -> dict[str, object]:
    return {m.ns: m for m in marker_array.markers if m.action == 0}


def _points(marker) -> np.ndarray:
    return np.array([(p.x, p.y, p.z) for p in marker.points])


def test_world_markers_match_the_recorded_motor_state_and_rays(recorded):
    msgs = recorded["messages"]
    world = make_world("arm", SEED, translation_amplitude=6.0)
    joints = {_ns(m.header.stamp): np.array(m.position) for _, m in msgs[topics.JOINT_STATES.absolute]}
    scans = {_ns(m.header.stamp): np.array(m.ranges, dtype=np.float32) for _, m in msgs[topics.SENSATION.absolute]}
    translations = np.vstack([np.asarray(m.data, dtype=np.float32).reshape(-1, 2) for _, m in msgs[topics.TRANSLATION.absolute]])
    pictures = [m for _, m in msgs[topics.WORLD_MARKERS.absolute]]
    assert len(pictures) >= 3
    stamps = [_ns(ma.markers[0].header.stamp) for ma in pictures]
    assert all(s > 0 for s in stamps) and stamps == sorted(stamps)
    assert all(m.header.frame_id == topics.WORLD_FRAME for ma in pictures for m in ma.markers)
    checked = rays_checked = 0
    for ma in pictures:
        stamp = _ns(ma.markers[0].header.stamp)
        if stamp not in joints:
            continue                                   # the start-up picture (before any command)
        by = _markers(ma)
        arm = _points(by["arm"])[:, :2]
        m = joints[stamp]
        # segment end points = forward kinematics (accumulated relative angles, the world's lengths)
        a = np.cumsum(m)
        fk = np.cumsum(world.segment_lengths[:, None] * np.stack([np.cos(a), np.sin(a)], axis=1), axis=0)
        assert np.allclose(arm[1:] - arm[0], fk, atol=1e-9)
        # the base sits at -t, t one of the recorded translations
        t = -arm[0]
        assert np.min(np.abs(translations - t).max(axis=1)) < 1e-5
        walls = _markers(ma)["walls"]
        assert np.allclose(np.array([(c.r, c.g, c.b) for c in walls.colors])[0::2], WALL_COLOURS, atol=1e-6)
        if stamp in scans:
            rays = _points(by["rays"])[:, :2]
            assert np.allclose(rays[0::2], arm[-1])
            assert np.allclose(np.linalg.norm(rays[1::2] - rays[0::2], axis=1), scans[stamp], rtol=1e-5, atol=1e-5)
            rays_checked += 1
        else:
            assert "rays" not in by                    # an invalid sample has no sensation, and no rays
        checked += 1
    assert checked >= 2 and rays_checked >= 1, (checked, rays_checked, len(pictures))


def test_point_clouds_are_the_published_encodings(recorded):
    msgs = recorded["messages"]
    encodings = [np.array(m.data, dtype=np.float32).reshape(m.layout.dim[0].size, -1) for _, m in msgs[topics.ENCODING.absolute]]
    p = np.array(msgs[topics.PROBE_POSITION.absolute][0][1].data, dtype=np.float32).reshape(-1, 2)
    clouds = [m for _, m in msgs[topics.ENCODING_CLOUD.absolute]]
    assert len(clouds) == len(msgs[topics.METRICS.absolute]) >= 3
    colours = position_colours(p.astype(np.float64))
    for c in clouds:
        assert c.header.frame_id == topics.ENCODING_FRAME and [f.name for f in c.fields] == ["x", "y", "z", "rgb"]
        rec = np.frombuffer(bytes(c.data), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
        xyz = np.stack([rec["x"], rec["y"], rec["z"]], axis=1)
        assert any(np.array_equal(xyz, h) for h in encodings)
        rgb = np.stack([(rec["rgb"] >> 16) & 255, (rec["rgb"] >> 8) & 255, rec["rgb"] & 255], axis=1) / 255.0
        assert np.abs(rgb - colours).max() <= 0.5 / 255 + 1e-9


def test_projection_markers_give_back_the_evaluators_q_p(recorded):
    msgs = recorded["messages"]
    metrics = {_ns(m.header.stamp): {kv.key: float(kv.value) for kv in m.status[0].values} for _, m in msgs[topics.METRICS.absolute]}
    p = np.array(msgs[topics.PROBE_POSITION.absolute][0][1].data, dtype=np.float32).reshape(-1, 2).astype(np.float64)
    panels = [m for _, m in msgs[topics.PROJECTION_MARKERS.absolute]]
    assert len(panels) == len(metrics)
    for ma in panels:
        by = _markers(ma)
        assert all(m.header.frame_id == topics.POSITION_FRAME for m in ma.markers)
        q = metrics[_ns(ma.markers[0].header.stamp)]            # stamped like its metrics message
        assert np.array_equal(_points(by["position"])[:, :2], p)
        proj = _points(by["projection"])[:, :2]
        lines = _points(by["error"])[:, :2]
        assert np.allclose(lines[0::2], proj) and np.allclose(lines[1::2], p)
        assert np.isclose(q_p_of(proj, p), q["Q_p"], rtol=1e-9, atol=1e-12), (q_p_of(proj, p), q)
        assert f"step {int(q['step'])}" in by["label"].text


def test_projection_is_the_affine_one(recorded):
    """The last panel's projection is the least-squares affine image of the last evaluated encoding."""
    msgs = recorded["messages"]
    p = np.array(msgs[topics.PROBE_POSITION.absolute][0][1].data, dtype=np.float32).reshape(-1, 2).astype(np.float64)
    last_cloud = msgs[topics.ENCODING_CLOUD.absolute][-1][1]
    rec = np.frombuffer(bytes(last_cloud.data), dtype=np.float32).reshape(-1, 4)[:, :3].astype(np.float64)
    proj = _points(_markers(msgs[topics.PROJECTION_MARKERS.absolute][-1][1])["projection"])[:, :2]
    assert np.allclose(proj, affine_projection(rec, p), atol=1e-9)
