"""A run folder as a ROS 2 bag in MCAP: joint states, torques, delays and errors as standard ROS 2 messages.

The file is laid out as rosbag2's MCAP storage writes a recording, so Foxglove, PlotJuggler and ``ros2 bag``
open it as one: profile ``ros2``, ``ros2msg`` schemas holding each type's full definition, ``cdr`` messages,
each channel's ``offered_qos_profiles``, and a ``rosbag2`` metadata record with ``ROS_DISTRO``.  Every stamp
is the run's own time (``t`` of ``timeseries.npz``, seconds of the run's time base) in nanoseconds, as both
``header.stamp`` and the MCAP log time; the wall clock appears nowhere.

Topics (a fleet's robots each under ``/<robot id>``), joint names from ``metrics.json`` (``joint0``, ... without):

  /joint_states/true              sensor_msgs/JointState  position q, velocity qd, effort tau (applied)
  /joint_states/desired           sensor_msgs/JointState  position q_d
  /joint_states/delayed           sensor_msgs/JointState  position y, the measurement the cloud holds
  /joint_states/predicted/<name>  sensor_msgs/JointState  position q_hat, velocity qd_hat of each predictor
  /torque/commanded               sensor_msgs/JointState  effort tau_cmd, as the cloud sent it
  /torque/applied                 sensor_msgs/JointState  effort tau, as the robot applied it
  /error/tracking                 sensor_msgs/JointState  position q_d - q
  /error/prediction/<name>        sensor_msgs/JointState  position q - q_hat, velocity qd - qd_hat
  /delay/effective                std_msgs/Float64        age of the held measurement, at every row
  /delay/shim/<channel>           std_msgs/Float64        each message's emulated delay, at its delivery time

A row holding a non-finite value is not published (before the first measurement arrives nothing is held; a
retired shadow predicts nothing), as a ROS node publishes nothing it does not have.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from delaylab.core.extras import require
from delaylab.results.metrics import prediction_error, tracking_error

DEFAULT_NAME = "run.mcap"

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64 = "std_msgs/msg/Float64"

# ros2msg schema text: the type's definition, then each dependency after rosbag2's delimiter line.
_DELIMITER = "=" * 80
MESSAGE_DEFINITIONS = {
    JOINT_STATE: f"""std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
{_DELIMITER}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{_DELIMITER}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
""",
    FLOAT64: "float64 data\n",
}

# QoS in rosbag2's integer form (bag metadata version 8): the form rosbag2 reads in a bag whose metadata record
# has no `serialized_metadata`, as this one's has not.  rmw's default profile: keep last 10, reliable, volatile,
# no deadline, lifespan or lease.
OFFERED_QOS_PROFILES = """- history: 1
  depth: 10
  reliability: 1
  durability: 2
  deadline:
    sec: 0
    nsec: 0
  lifespan:
    sec: 0
    nsec: 0
  liveliness: 1
  liveliness_lease_duration:
    sec: 0
    nsec: 0
  avoid_ros_namespace_conventions: false"""
# Humble's rosbag2 writes this layout (a metadata record with ROS_DISTRO only, integer QoS); later ones read it so.
ROS_DISTRO = "humble"


class ExportError(ValueError):
    """A folder or option that cannot be exported; the message names it."""


@dataclass(frozen=True)
class Series:
    """One topic's messages: a row per stamp, the message's fields as arrays (rows x joints, or rows)."""

    topic: str
    msgtype: str
    t: np.ndarray  # [s], the run's time base
    fields: dict[str, np.ndarray]
    names: tuple[str, ...] = ()  # JointState.name


# ---------------------------------------------------------------- reading a run folder


def _read_metrics(folder: Path) -> dict:
    path = folder / "metrics.json"
    if not folder.is_dir():
        raise ExportError(f"{folder}: not a folder")
    if not path.is_file():
        raise ExportError(f"{folder}: no metrics.json (not a run folder of delaylab run or up)")
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ExportError(f"{path}: cannot read it: {exc}") from None


REQUIRED_SERIES = ("t", "q", "qd", "q_desired", "tau_cmd", "tau", "y", "effective_delay")


def _read_timeseries(folder: Path) -> dict:
    path = folder / "timeseries.npz"
    if not path.is_file():
        raise ExportError(f"{folder}: no timeseries.npz")
    try:
        with np.load(path) as z:
            ts = {key: z[key] for key in z.files}
    except (OSError, ValueError) as exc:
        raise ExportError(f"{path}: cannot read it: {exc}") from None
    missing = [key for key in REQUIRED_SERIES if key not in ts]
    if missing:
        raise ExportError(f"{path}: no {', '.join(missing)}")
    return ts


def read_runs(folder: Path) -> list[tuple[str, dict, dict]]:
    """(topic namespace, metrics, time series) of each robot in a run folder: '' for a one-robot run."""
    metrics = _read_metrics(folder)
    if "robots" not in metrics:
        return [("", metrics, _read_timeseries(folder))]
    # A fleet: one folder per robot; a robot that never started (verdict missing) left none.
    runs = [(f"/{rid}", _read_metrics(folder / rid), _read_timeseries(folder / rid))
            for rid, m in metrics["robots"].items() if m.get("verdict") != "missing"]
    if not runs:
        raise ExportError(f"{folder}: no robot of the fleet left data")
    return runs


# ---------------------------------------------------------------- what each topic carries


def joint_names(metrics: dict, dof: int) -> tuple[str, ...]:
    names = metrics.get("joint_names")
    if isinstance(names, list) and len(names) == dof:
        return tuple(str(n) for n in names)
    return tuple(f"joint{j}" for j in range(dof))


def predictor_names(ts: dict) -> list[str]:
    """Every predictor with a recorded q_hat and qd_hat, in the time series' order (the in-loop one first)."""
    return [m.group(1) for key in ts if (m := re.fullmatch(r"q_hat_(.+)", key)) and f"qd_hat_{m.group(1)}" in ts]


def shim_channels(ts: dict) -> list[str]:
    return [m.group(1) for key in ts if (m := re.fullmatch(r"shim_delay_(.+)", key)) and f"shim_t_{m.group(1)}" in ts]


def run_series(metrics: dict, ts: dict, namespace: str = "") -> list[Series]:
    """Every topic of one robot's run."""
    t = ts["t"]
    names = joint_names(metrics, ts["q"].shape[1])

    # Torques are JointState efforts rather than Float64MultiArray: they carry the joint names and a header
    # stamp, so Foxglove and PlotJuggler label and time them like the joint states they sit beside.
    def joints(topic, **fields):
        return Series(namespace + topic, JOINT_STATE, t, fields, names)

    out = [
        joints("/joint_states/true", position=ts["q"], velocity=ts["qd"], effort=ts["tau"]),
        joints("/joint_states/desired", position=ts["q_desired"]),
        joints("/joint_states/delayed", position=ts["y"]),
    ]
    predictors = predictor_names(ts)
    out += [joints(f"/joint_states/predicted/{p}", position=ts[f"q_hat_{p}"], velocity=ts[f"qd_hat_{p}"])
            for p in predictors]
    out += [joints("/torque/commanded", effort=ts["tau_cmd"]), joints("/torque/applied", effort=ts["tau"]),
            joints("/error/tracking", position=tracking_error(ts))]
    for p in predictors:
        e_q, e_qd = prediction_error(ts, p)
        out.append(joints(f"/error/prediction/{p}", position=e_q, velocity=e_qd))
    # std_msgs/Float64 has no header: the MCAP log time is the stamp.
    out.append(Series(namespace + "/delay/effective", FLOAT64, t, {"data": ts["effective_delay"]}))
    out += [Series(f"{namespace}/delay/shim/{ch}", FLOAT64, ts[f"shim_t_{ch}"], {"data": ts[f"shim_delay_{ch}"]})
            for ch in shim_channels(ts)]
    return out


# ---------------------------------------------------------------- stamps and rows


def stamps_ns(t: np.ndarray) -> np.ndarray:
    """Seconds of the run's time base as integer nanoseconds (MCAP's log time and header.stamp)."""
    return np.rint(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)


def published_rows(series: Series, rate_hz: float | None) -> np.ndarray:
    """Indexes of the rows published: every finite one, or with ``rate_hz`` the first in each 1/rate_hz period."""
    finite = np.ones(len(series.t), dtype=bool)
    for values in series.fields.values():
        finite &= np.isfinite(values.reshape(len(values), -1)).all(axis=1)
    rows = np.flatnonzero(finite & np.isfinite(series.t))
    if rate_hz is None or len(rows) == 0:
        return rows
    period_ns = max(round(1e9 / rate_hz), 1)
    bins = stamps_ns(series.t[rows]) // period_ns  # in integer nanoseconds: no row lands in its neighbour's period
    return rows[np.r_[True, bins[1:] != bins[:-1]]]


def _message(series: Series, lists: dict[str, list], row: int, stamp: int) -> dict:
    if series.msgtype == FLOAT64:
        return {"data": lists["data"][row]}
    sec, nanosec = divmod(stamp, 1_000_000_000)
    return {"header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": ""}, "name": list(series.names),
            **{f: lists[f][row] if f in lists else [] for f in ("position", "velocity", "effort")}}


# ---------------------------------------------------------------- writing


def write_mcap(series: list[Series], out: Path, *, rate_hz: float | None = None) -> int:
    """Write ``series`` to ``out`` as a ROS 2 bag, messages in log-time order; returns the number of messages."""
    # The ros2 Writer of mcap-ros2-support registers channels without metadata, and rosbag2's profile
    # requires offered_qos_profiles on each: its CDR encoder drives mcap's own Writer instead.
    require("ros", "writing MCAP", "mcap.writer", "mcap_ros2._dynamic")
    from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType, Writer
    from mcap_ros2._dynamic import serialize_dynamic

    if rate_hz is not None and not rate_hz > 0:
        raise ExportError(f"rate_hz (--rate-hz) must be > 0, got {rate_hz}")
    rows = [published_rows(s, rate_hz) for s in series]
    stamps = [stamps_ns(s.t[r]) for s, r in zip(series, rows)]
    which = np.concatenate([np.full(len(r), i) for i, r in enumerate(rows)]).astype(np.int64)
    row = np.concatenate(rows).astype(np.int64)
    stamp = np.concatenate(stamps).astype(np.int64)
    order = np.lexsort((row, which, stamp))  # by time, then topic, then row

    out.parent.mkdir(parents=True, exist_ok=True)
    encoders = {name: serialize_dynamic(name, text)[name] for name, text in MESSAGE_DEFINITIONS.items()}
    partial = out.with_name(out.name + ".tmp")  # a bag cut short by an error never takes the bag's name
    try:
        with partial.open("wb") as f:
            # No attachments, so no attachment index: its empty group's summary offset is what `mcap doctor` flags.
            writer = Writer(f, compression=CompressionType.ZSTD,
                            index_types=IndexType.CHUNK | IndexType.MESSAGE | IndexType.METADATA)
            writer.start(profile="ros2", library=f"delaylab {LIBRARY_IDENTIFIER}")
            writer.add_metadata("rosbag2", {"ROS_DISTRO": ROS_DISTRO})
            schema = {name: writer.register_schema(name, "ros2msg", text.encode())
                      for name, text in MESSAGE_DEFINITIONS.items() if any(s.msgtype == name for s in series)}
            channel = [writer.register_channel(s.topic, "cdr", schema[s.msgtype],
                                               {"offered_qos_profiles": OFFERED_QOS_PROFILES}) for s in series]
            lists = [{f: v.tolist() for f, v in s.fields.items()} for s in series]
            for k in order.tolist():
                i, r, ns = int(which[k]), int(row[k]), int(stamp[k])
                data = encoders[series[i].msgtype](_message(series[i], lists[i], r, ns))
                writer.add_message(channel[i], log_time=ns, data=data, publish_time=ns)
            writer.finish()
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    partial.replace(out)
    return len(order)


def export_run(folder: Path, out: Path | None = None, *, rate_hz: float | None = None) -> tuple[Path, int]:
    """The run (or fleet) in ``folder`` as a ROS 2 bag at ``out`` (default ``folder/run.mcap``): (path, messages)."""
    folder = Path(folder)
    series = [s for namespace, m, ts in read_runs(folder) for s in run_series(m, ts, namespace)]
    out = Path(out) if out is not None else folder / DEFAULT_NAME
    return out, write_mcap(series, out, rate_hz=rate_hz)
