"""MCAP bag I/O: rosbag2 layout, full message definitions, byte-identical CDR, damaged bags."""
import sys
import warnings

import numpy as np
import pytest
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message

from sm_msgs_py import bag, cdr, codecs, topics
from proc_util import REPO

sys.path.insert(0, str(REPO / "tests" / "procs"))
from contract_messages import messages  # noqa: E402

SEP = "=" * 80


def _contract_messages():
    """[(topic, type, msg)]: every contract type, several messages per topic."""
    out = []
    for topic, msg in messages(11, 6):
        out.append((topic, bag._type_name_of(msg), msg))
    out.append(("/sm/ground_truth/translation", "std_msgs/msg/Float32MultiArray",
                codecs.encode_translations(np.ones((3, 2), np.float32), np.zeros((3, 2), np.float32))))
    return out


def _write(path, items, **kw):
    with bag.BagWriter(path, **kw) as w:
        for i, (topic, type_name, msg) in enumerate(items):
            w.add_topic(topic, type_name, topics.STREAM_QOS)
            w.write(topic, msg, 1_000 + i)
    return path


def test_message_definition_matches_rosbag2_format():
    text = bag.message_definition("sensor_msgs/msg/JointState")
    blocks = text.split("\n" + SEP + "\n")
    assert blocks[0] == (bag._interface_file("sensor_msgs/msg/JointState", ".msg").read_text())
    assert [b.split("\n", 1)[0] for b in blocks[1:]] == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert blocks[1].split("\n", 1)[1] == bag._interface_file("std_msgs/msg/Header", ".msg").read_text()
    # Short and long type names give the same text; each dependency appears once.
    assert bag.message_definition("sensor_msgs/JointState") == text
    diag = bag.message_definition("diagnostic_msgs/msg/DiagnosticArray")
    heads = [line for line in diag.split("\n") if line.startswith("MSG: ")]
    assert heads == ["MSG: diagnostic_msgs/DiagnosticStatus", "MSG: diagnostic_msgs/KeyValue",
                     "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    f32 = bag.message_definition("std_msgs/msg/Float32MultiArray")
    assert [line for line in f32.split("\n") if line.startswith("MSG: ")] == [
        "MSG: std_msgs/MultiArrayLayout", "MSG: std_msgs/MultiArrayDimension"]
    assert SEP not in bag.message_definition("std_msgs/msg/String")


def test_roundtrip_every_contract_type_and_mcap_layout(tmp_path):
    items = _contract_messages()
    path = _write(tmp_path / "all.mcap", items)
    got = list(bag.read_messages(path))
    assert [(t, ty, lt) for t, ty, lt, _ in got] == [(t, ty, 1_000 + i) for i, (t, ty, _) in enumerate(items)]
    for (_, _, _, m), (_, _, sent) in zip(got, items):
        assert m == sent
    # Raw bytes are exactly cdr.serialize and deserialize back equal.
    raw = list(bag.read_messages(path, decode=False))
    for (_, ty, _, data), (_, _, sent) in zip(raw, items):
        assert bytes(data) == cdr.serialize(sent)
        assert deserialize_message(bytes(data), type(sent)) == sent
    # mcap's own reader: header, schemas, channels, statistics.
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None and summary.chunk_indexes
    assert summary.statistics.message_count == len(items)
    by_topic = {ch.topic: summary.statistics.channel_message_counts[cid] for cid, ch in summary.channels.items()}
    assert by_topic == {t: 1 for t, _, _ in items}
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        assert ch.message_encoding == "cdr" and schema.encoding == "ros2msg"
        assert schema.data.decode() == bag.message_definition(schema.name)
        assert schema.name.count("/") == 2
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
        assert "reliability: reliable" in ch.metadata["offered_qos_profiles"]
    js = next(s for s in summary.schemas.values() if s.name == "sensor_msgs/msg/JointState").data.decode()
    assert f"{SEP}\nMSG: std_msgs/Header\n" in js and f"{SEP}\nMSG: builtin_interfaces/Time\n" in js
    s = bag.bag_summary(path)
    assert s["indexed"] and not s["damaged"] and s["message_count"] == len(items)
    assert s["types"]["/test/joint_state"] == "sensor_msgs/msg/JointState"
    # Topic filter.
    assert [t for t, *_ in bag.read_messages(path, topics=["/test/laser"])] == ["/test/laser"]


def test_qos_yaml_matches_rosbag2_jazzy_form():
    text = bag.qos_to_yaml([topics.LATCHED_QOS])
    assert text.splitlines() == [
        "- history: keep_last", "  depth: 1", "  reliability: reliable", "  durability: transient_local",
        "  deadline:", "    sec: 0", "    nsec: 0", "  lifespan:", "    sec: 0", "    nsec: 0",
        "  liveliness: system_default", "  liveliness_lease_duration:", "    sec: 0", "    nsec: 0",
        "  avoid_ros_namespace_conventions: false"]


def _many(n):
    rng = np.random.default_rng(3)
    return [("/sm/transitions", "std_msgs/msg/Float32MultiArray",
             codecs.encode_transitions(*(rng.standard_normal((20, 3)).astype(np.float32) for _ in range(4))))
            for _ in range(n)]


def test_truncated_and_corrupt_bags_yield_an_intact_prefix(tmp_path):
    items = _many(300)  # ~30 KiB each chunk of 4 KiB -> many chunks
    path = _write(tmp_path / "full.mcap", items, chunk_size=4096)
    data = path.read_bytes()
    expected = [cdr.serialize(m) for _, _, m in items]
    for frac in (0.03, 0.25, 0.5, 0.77, 0.99, 0.999):
        cut = tmp_path / f"cut_{frac}.mcap"
        cut.write_bytes(data[: int(len(data) * frac)])
        reader = bag.BagReader(cut)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            got = [bytes(m.message) for m in reader.messages(decode=False)]
        assert got == expected[: len(got)], frac  # a prefix, nothing garbled
        assert reader.damaged and any(issubclass(w.category, bag.BagDamagedWarning) for w in caught)
        if frac >= 0.5:
            assert len(got) > 0
        assert not bag.bag_summary(cut)["indexed"]
        # Decoded reads stop at the same place.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", bag.BagDamagedWarning)
            assert len(list(bag.read_messages(cut))) == len(got)
    # Corrupt the last chunk in place (summary intact): the earlier chunks still come out and
    # the loss is counted from the statistics.
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    last = max(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    bad = bytearray(data)
    mid = last.chunk_start_offset + last.chunk_length - 64
    bad[mid:mid + 16] = b"\xff" * 16
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(bytes(bad))
    reader = bag.BagReader(corrupt)
    with pytest.warns(bag.BagDamagedWarning):
        got = [bytes(m.message) for m in reader.messages(decode=False)]
    assert 0 < len(got) < len(items) and got == expected[: len(got)]
    assert reader.lost == len(items) - len(got)


def test_close_from_a_signal_handler_during_a_write_finishes_the_file(tmp_path):
    path = tmp_path / "sig.mcap"
    w = bag.BagWriter(path)
    w.add_topic("/sm/transitions", "std_msgs/msg/Float32MultiArray")
    msg = _many(1)[0][2]
    w._busy += 1          # as if a SIGINT handler ran close() in the middle of write_raw
    w.close()
    assert not w.closed
    w._done()             # the interrupted write returns: the file is finished then
    assert w.closed
    with pytest.raises(ValueError):
        w.write("/sm/transitions", msg, 1)
    w.close()             # idempotent
    assert bag.bag_summary(path)["indexed"]


# ---------------------------------------------------------------- rosbag2 bag folders
def _record_folder(folder, n_transitions=7, t0=5_000):
    items = _many(n_transitions)
    with bag.BagWriter(folder) as w:
        w.add_topic(topics.TRANSITIONS.name, topics.TRANSITIONS.type, topics.TRANSITIONS.qos)
        w.add_topic("/robot1/" + topics.LEARNER_STATUS.name, topics.LEARNER_STATUS.type, [topics.LEARNER_STATUS.qos])
        for i, (_, _, msg) in enumerate(items):
            w.write(topics.TRANSITIONS.name, msg, t0 + 10 * i)
        w.write("/robot1/" + topics.LEARNER_STATUS.name, codecs.encode_metrics({"step": 3}, "sm_learner"), t0 + 1)
    return items


def test_bag_folder_is_what_rosbag2_writes_and_an_independent_reader_opens(tmp_path):
    from rosbags.rosbag2 import Reader
    folder = tmp_path / "run1"
    items = _record_folder(folder)
    assert sorted(p.name for p in folder.iterdir()) == ["metadata.yaml", "run_0.mcap"]
    info = bag.read_bag_metadata(folder)
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == ["run_0.mcap"] and info["files"][0]["path"] == "run_0.mcap"
    assert info["starting_time"]["nanoseconds_since_epoch"] == 5_000
    assert info["duration"]["nanoseconds"] == 10 * (len(items) - 1)
    by_topic = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert by_topic["/sm/transitions"]["message_count"] == len(items)
    status = by_topic["/robot1/sm/learner/status"]["topic_metadata"]
    assert status["type"] == "diagnostic_msgs/msg/DiagnosticArray" and status["serialization_format"] == "cdr"
    assert status["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert status["offered_qos_profiles"][0]["depth"] == 1 and status["type_description_hash"].startswith("RIHS01_")
    # rosbags' rosbag2 reader (not our code) opens the folder; its counts are the messages it reads
    with Reader(folder) as reader:
        assert reader.message_count == info["message_count"] == len(items) + 1
        read: dict = {}
        for conn, _, raw in reader.messages():
            read.setdefault(conn.topic, []).append(bytes(raw))
        assert {c.topic: c.msgcount for c in reader.connections} == {t: len(v) for t, v in read.items()}
        assert read["/sm/transitions"] == [cdr.serialize(m) for _, _, m in items]
        qos = next(c for c in reader.connections if c.topic == "/robot1/sm/learner/status").ext.offered_qos_profiles
        assert qos[0].depth == 1 and qos[0].durability.name == "TRANSIENT_LOCAL"
    # the rosbag2 metadata record inside the MCAP holds the same metadata (rosbag2_storage_mcap's form)
    with open(folder / "run_0.mcap", "rb") as f:
        records = [m for m in make_reader(f).iter_metadata() if m.name == "rosbag2"]
    assert len(records) == 1 and set(records[0].metadata) == {"serialized_metadata"}
    import yaml
    assert yaml.safe_load(records[0].metadata["serialized_metadata"]) == info
    # our readers take the folder as well as the file
    assert bag.bag_summary(folder)["message_counts"] == bag.bag_summary(folder / "run_0.mcap")["message_counts"]
    assert len(list(bag.read_messages(folder, topics=[topics.TRANSITIONS.name]))) == len(items)


def test_a_second_recording_into_the_folder_adds_a_file_and_keeps_the_first(tmp_path):
    from rosbags.rosbag2 import Reader
    folder = tmp_path / "run"
    first = _record_folder(folder, 4, t0=1_000)
    second = _record_folder(folder, 3, t0=9_000)
    info = bag.read_bag_metadata(folder)
    assert info["relative_file_paths"] == ["run_0.mcap", "run_1.mcap"]
    assert [f["message_count"] for f in info["files"]] == [5, 4] and info["message_count"] == 9
    assert info["starting_time"]["nanoseconds_since_epoch"] == 1_000
    assert info["duration"]["nanoseconds"] == 9_000 + 20 - 1_000
    assert bag.bag_files(folder) == [folder / "run_0.mcap", folder / "run_1.mcap"]
    assert bag.bag_summary(folder)["message_counts"]["/sm/transitions"] == len(first) + len(second)
    with Reader(folder) as reader:
        n = sum(1 for c, _, _ in reader.messages() if c.topic == "/sm/transitions")
        assert n == len(first) + len(second) == {c.topic: c.msgcount for c in reader.connections}["/sm/transitions"]
    # one reader for the folder: both files, in log-time order (what ros2 bag record --max-bag-size leaves)
    r = bag.BagReader(folder)
    got = [m.log_time_ns for m in r.messages(topics=["/sm/transitions"], decode=False)]
    assert len(got) == len(first) + len(second) and got == sorted(got)
    assert r.files == [folder / "run_0.mcap", folder / "run_1.mcap"] and r.indexed and not r.damaged
    assert r.summary()["message_counts"] == bag.bag_summary(folder)["message_counts"]
    with pytest.raises(bag.BagFormatError, match="2 files: schemas and channels are per file"):
        r.schemas_and_channels()


def test_bag_errors_name_the_file_and_are_of_one_family(tmp_path):
    with pytest.raises(bag.BagNotFoundError, match=str(tmp_path / "nope")):
        bag.BagReader(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(bag.BagNotFoundError, match="holds no .mcap file"):
        bag.bag_files(tmp_path / "empty")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "metadata.yaml").write_text("- a list\n")
    with pytest.raises(bag.BagFormatError, match="no rosbag2_bagfile_information"):
        bag.read_bag_metadata(tmp_path / "bad")
    w = bag.BagWriter(tmp_path / "w.mcap")
    with pytest.raises(bag.BagTopicError, match=r"w.mcap: topic /x was not added"):
        w.write_raw("/x", b"", 1)
    w.close()
    with pytest.raises(bag.BagError, match="is closed"):
        w.add_metadata("m", {})
    for cls in (bag.BagNotFoundError, bag.BagFormatError, bag.BagTopicError):
        assert issubclass(cls, bag.BagError) and issubclass(cls, ValueError)
