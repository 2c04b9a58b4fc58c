"""`delaylab export --format mcap`: a run as a ROS 2 bag, read back with rosbags and compared with the run's files.

The writer is mcap with mcap-ros2-support's CDR encoder; the reader here is rosbags (its rosbag2 MCAP storage
and its own ROS 2 Humble message types), so an encoding, a stamp or a topic that differs fails.  Values are
compared exactly: what the bag holds is float64, as timeseries.npz is.  The file layout (profile, metadata,
the order of messages in the file) is read by hand from the MCAP records.
"""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
import zstandard
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from delaylab.cli import main

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper.yaml"
FLEET4 = REPO / "scenarios" / "fleet4.yaml"
TYPES = get_typestore(Stores.ROS2_HUMBLE)
JOINT_STATE, FLOAT64 = "sensor_msgs/msg/JointState", "std_msgs/msg/Float64"
PREDICTORS = ("pid", "high_gain_3")  # paper.yaml's predictor and its shadow


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("export") / "paper"
    assert main(["run", str(PAPER), "--set", "duration_s=2", "--set", "metrics.transient_s=1", "--no-recording",
                 "--quiet", "--out", str(out)]) == 0
    return out


# ---------------------------------------------------------------- what the bag should hold, from the run's files


def expected_topics(folder: Path, namespace: str = "") -> dict[str, tuple[str, np.ndarray, dict, list]]:
    """topic -> (type, stamps [s], fields, joint names), written out from the run's own files."""
    with np.load(folder / "timeseries.npz") as z:
        ts = {key: z[key] for key in z.files}
    metrics = json.loads((folder / "metrics.json").read_text())
    names = metrics.get("joint_names") or [f"joint{j}" for j in range(ts["q"].shape[1])]
    t = ts["t"]
    topics = {
        "/joint_states/true": (JOINT_STATE, t, {"position": ts["q"], "velocity": ts["qd"], "effort": ts["tau"]}),
        "/joint_states/desired": (JOINT_STATE, t, {"position": ts["q_desired"]}),
        "/joint_states/delayed": (JOINT_STATE, t, {"position": ts["y"]}),
        "/torque/commanded": (JOINT_STATE, t, {"effort": ts["tau_cmd"]}),
        "/torque/applied": (JOINT_STATE, t, {"effort": ts["tau"]}),
        "/error/tracking": (JOINT_STATE, t, {"position": ts["q_desired"] - ts["q"]}),
        "/delay/effective": (FLOAT64, t, {"data": ts["effective_delay"]}),
    }
    for name in PREDICTORS:
        q_hat, qd_hat = ts[f"q_hat_{name}"], ts[f"qd_hat_{name}"]
        topics[f"/joint_states/predicted/{name}"] = (JOINT_STATE, t, {"position": q_hat, "velocity": qd_hat})
        topics[f"/error/prediction/{name}"] = (JOINT_STATE, t, {"position": ts["q"] - q_hat,
                                                                 "velocity": ts["qd"] - qd_hat})
    for channel in ("measurement", "command"):
        topics[f"/delay/shim/{channel}"] = (FLOAT64, ts[f"shim_t_{channel}"], {"data": ts[f"shim_delay_{channel}"]})
    out = {}
    for topic, (msgtype, stamps, fields) in topics.items():
        # A row is published when every value in it is finite (nothing is held before the first measurement).
        rows = [i for i in range(len(stamps)) if all(np.all(np.isfinite(v[i])) for v in fields.values())]
        out[namespace + topic] = (msgtype, stamps[rows], {f: v[rows] for f, v in fields.items()}, names)
    return out


def stamp_ns(seconds: float) -> int:
    return round(float(seconds) * 1e9)


# ---------------------------------------------------------------- reading the bag


def read_bag(path: Path) -> tuple[dict, dict]:
    """(topic -> [(log time ns, message)], topic -> connection), by rosbags with its own message types."""
    messages, connections = {}, {}
    with Reader(path) as reader:
        for c in reader.connections:
            connections[c.topic] = c
            messages[c.topic] = []
        for c, log_time, raw in reader.messages():
            messages[c.topic].append((log_time, TYPES.deserialize_cdr(raw, c.msgtype)))
    return messages, connections


def mcap_records(path: Path) -> list[tuple[int, bytes]]:
    """(opcode, body) of every MCAP record in file order, chunks opened, read by hand from the file layout."""
    data = path.read_bytes()
    assert data[:8] == data[-8:] == b"\x89MCAP0\r\n"

    def records(buf: bytes, at: int, end: int):
        while at < end:
            opcode, length = struct.unpack_from("<BQ", buf, at)
            yield opcode, buf[at + 9: at + 9 + length]
            at += 9 + length

    out = []
    for opcode, body in records(data, 8, len(data) - 8):
        out.append((opcode, body))
        if opcode == 0x06:  # a chunk: start and end time, size, crc, compression, then its records
            _, _, size, _ = struct.unpack_from("<QQQI", body, 0)
            compression, at = string_at(body, 28)
            (length,) = struct.unpack_from("<Q", body, at)
            inner = body[at + 8: at + 8 + length]
            assert compression == "zstd"
            inner = zstandard.ZstdDecompressor().decompress(inner, max_output_size=size)
            out += list(records(inner, 0, len(inner)))
    return out


def string_at(body: bytes, at: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", body, at)
    return body[at + 4: at + 4 + n].decode(), at + 4 + n


def metadata_record(body: bytes) -> tuple[str, dict]:
    """A Metadata record's name and map (a byte length, then key and value strings)."""
    name, at = string_at(body, 0)
    (size,) = struct.unpack_from("<I", body, at)
    at, end, pairs = at + 4, at + 4 + size, {}
    while at < end:
        key, at = string_at(body, at)
        pairs[key], at = string_at(body, at)
    return name, pairs


def log_times_in_file_order(path: Path) -> list[int]:
    # A Message record: channel id u16, sequence u32, then its log time u64.
    return [struct.unpack_from("<Q", body, 6)[0] for opcode, body in mcap_records(path) if opcode == 0x05]


# ---------------------------------------------------------------- comparing


def assert_topic(topic, got, expected):
    msgtype, stamps, fields, names = expected
    assert len(got) == len(stamps) > 0, f"{topic}: {len(got)} messages, expected {len(stamps)}"
    for k, (log_time, msg) in enumerate(got):
        assert log_time == stamp_ns(stamps[k]), (topic, k)
        if msgtype == FLOAT64:
            assert msg.data == fields["data"][k], (topic, k)
            continue
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == log_time, (topic, k)
        assert list(msg.name) == names, topic
        for field in ("position", "velocity", "effort"):
            value = getattr(msg, field)
            if field in fields:
                assert value.dtype == np.float64
                np.testing.assert_array_equal(value, fields[field][k], err_msg=f"{topic} {field} {k}")
            else:
                assert len(value) == 0, (topic, field)


def assert_bag_is_the_run(bag: Path, expected: dict):
    messages, connections = read_bag(bag)
    assert sorted(messages) == sorted(expected)
    for topic, exp in expected.items():
        c = connections[topic]
        assert c.msgtype == exp[0] and c.ext.serialization_format == "cdr", topic
        assert_topic(topic, messages[topic], exp)
    # In time order in the file, across topics: rosbag2 of some distros plays a bag in file order.
    order = log_times_in_file_order(bag)
    assert len(order) == sum(len(m) for m in messages.values()) and order == sorted(order)


# ---------------------------------------------------------------- tests


def test_a_run_exports_as_a_ros2_bag_that_holds_every_value_and_stamp(paper_run, capsys):
    bag = paper_run / "run.mcap"
    assert main(["export", str(paper_run), "--format", "mcap"]) == 0
    assert str(bag) in capsys.readouterr().out
    expected = expected_topics(paper_run)
    assert_bag_is_the_run(bag, expected)
    with np.load(paper_run / "timeseries.npz") as z:
        rows = len(z["t"])
    assert len(expected["/joint_states/true"][1]) == rows  # every row
    assert 0 < len(expected["/joint_states/delayed"][1]) < rows  # but those before the first measurement


def write_run(folder: Path, ts: dict, metrics: dict) -> Path:
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps(metrics))
    np.savez(folder / "timeseries.npz", **ts)
    return folder


def test_each_series_lands_on_its_own_topic(tmp_path):
    """A run written by hand, every series different, so a series on the wrong topic or field shows."""
    rows = 4
    t = np.array([0.0, 0.25, 0.5, 0.75])

    def series(base):
        return base + np.arange(2 * rows, dtype=float).reshape(rows, 2) / 16

    ts = {"t": t, "q": series(1), "qd": series(2), "q_desired": series(3), "tau_cmd": series(4), "tau": series(5),
          "y": series(6), "y_t_sample": t - 0.125, "effective_delay": np.full(rows, 0.125),
          "q_hat_pid": series(7), "qd_hat_pid": series(8), "q_hat_high_gain_3": series(9),
          "qd_hat_high_gain_3": series(10), "shim_t_measurement": np.array([0.125, 0.375]),
          "shim_delay_measurement": np.array([0.0625, 0.25]), "shim_t_command": np.array([0.5]),
          "shim_delay_command": np.array([0.0]), "shim_t_command_counts": np.array([0.75])}
    ts["y"][0] = ts["effective_delay"][0] = np.nan  # nothing held yet
    ts["q_hat_high_gain_3"][3] = ts["qd_hat_high_gain_3"][3] = np.nan  # the shadow retired
    folder = write_run(tmp_path / "run", ts, {"joint_names": ["shoulder", "elbow"]})
    assert main(["export", str(folder), "--format", "mcap", "--out", str(tmp_path / "hand.mcap")]) == 0
    expected = expected_topics(folder)
    assert_bag_is_the_run(tmp_path / "hand.mcap", expected)
    messages, _ = read_bag(tmp_path / "hand.mcap")
    assert [s for s, _ in messages["/delay/shim/measurement"]] == [125_000_000, 375_000_000]
    assert [s for s, _ in messages["/joint_states/delayed"]] == [250_000_000, 500_000_000, 750_000_000]
    assert len(messages["/joint_states/predicted/high_gain_3"]) == len(messages["/error/prediction/high_gain_3"]) == 3
    np.testing.assert_array_equal(messages["/error/tracking"][1][1].position, [3 - 1, 3 - 1])
    assert list(messages["/torque/applied"][0][1].name) == ["shoulder", "elbow"]


def test_rate_hz_keeps_the_first_message_of_each_period(paper_run, tmp_path):
    bag = tmp_path / "100hz.mcap"
    assert main(["export", str(paper_run), "--format", "mcap", "--out", str(bag), "--rate-hz", "100"]) == 0
    expected = {}
    for topic, (msgtype, stamps, fields, names) in expected_topics(paper_run).items():
        keep, period = [], None
        for k, s in enumerate(stamps):
            if stamp_ns(s) // 10_000_000 != period:
                keep.append(k)
                period = stamp_ns(s) // 10_000_000
        expected[topic] = (msgtype, stamps[keep], {f: v[keep] for f, v in fields.items()}, names)
    assert len(expected["/joint_states/true"][1]) == 200  # 2 s at 100 Hz
    assert_bag_is_the_run(bag, expected)


def test_the_bag_carries_what_rosbag2_writes(paper_run, tmp_path):
    """What ros2 bag, Foxglove and PlotJuggler read besides the messages: profile, schemas, QoS, ROS_DISTRO."""
    bag = tmp_path / "ros2.mcap"
    assert main(["export", str(paper_run), "--format", "mcap", "--out", str(bag)]) == 0
    records = mcap_records(bag)
    assert records[0][0] == 0x01 and string_at(records[0][1], 0)[0] == "ros2"  # the header's profile
    metadata = dict(metadata_record(body) for opcode, body in records if opcode == 0x0C)
    assert metadata["rosbag2"]["ROS_DISTRO"]  # what rosbag2's MCAP storage reads of a bag's metadata
    with Reader(bag) as reader:  # rosbags refuses a file whose profile is not ros2
        for c in reader.connections:
            assert c.msgdef.format.name == "MSG"
            # The schema text defines the type and its dependencies exactly as ROS 2 Humble does.
            for name, fields in get_types_from_msg(c.msgdef.data, c.msgtype).items():
                assert fields == TYPES.fielddefs[name], (c.topic, name)
            # Dependencies named as rosbag2 names them: Foxglove's parser finds no `std_msgs/Header` under
            # `MSG: std_msgs/msg/Header`.
            assert all("/msg/" not in line for line in c.msgdef.data.splitlines() if line.startswith("MSG: "))
            assert len(c.ext.offered_qos_profiles) == 1, c.topic
            qos = c.ext.offered_qos_profiles[0]
            assert (qos.history.name, qos.depth, qos.reliability.name, qos.durability.name) == \
                   ("KEEP_LAST", 10, "RELIABLE", "VOLATILE"), c.topic


def test_a_fleet_exports_each_robot_under_its_namespace(tmp_path):
    out = tmp_path / "fleet"
    assert main(["run", str(FLEET4), "--set", "duration_s=1", "--set", "metrics.transient_s=0.5", "--no-recording",
                 "--quiet", "--out", str(out)]) == 0
    assert main(["export", str(out), "--format", "mcap"]) == 0
    expected = {}
    for rid in ("arm0", "arm1", "arm2", "arm3"):
        expected.update(expected_topics(out / rid, f"/{rid}"))
    assert_bag_is_the_run(out / "run.mcap", expected)


def test_bad_folders_exit_2_naming_the_folder(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    no_series = tmp_path / "no_series"
    no_series.mkdir()
    (no_series / "metrics.json").write_text("{}")
    fleet = tmp_path / "fleet"
    fleet.mkdir()
    (fleet / "metrics.json").write_text(json.dumps({"robots": {"arm0": {"verdict": "ok"}}}))
    for folder, needle in [(empty, f"{empty}: no metrics.json"), (no_series, f"{no_series}: no timeseries.npz"),
                           (fleet, f"{fleet / 'arm0'}: not a folder"), (tmp_path / "gone", "gone: not a folder")]:
        assert main(["export", str(folder), "--format", "mcap"]) == 2, folder
        assert needle in capsys.readouterr().err
    assert not list(tmp_path.rglob("*.mcap"))


def test_without_the_ros_extra_export_is_exit_2_naming_the_extra_and_its_install(paper_run, tmp_path, capsys,
                                                                                 monkeypatch):
    monkeypatch.setitem(sys.modules, "mcap_ros2._dynamic", None)  # an import of it raises ImportError
    assert main(["export", str(paper_run), "--format", "mcap", "--out", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert "writing MCAP needs the ros extra" in err and ".venv/bin/pip install -e '.[ros]'" in err
    assert not (tmp_path / "x.mcap").exists()
