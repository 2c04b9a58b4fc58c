"""Binary wire format for messages crossing the network.

Fixed little-endian layout, version byte up front, so a robot and a cloud
built from different commits fail loudly instead of misreading each other.
Pure ``struct`` + ``numpy``: no pickle, since a receiver must never execute
what a peer sends.  The payload goes through ``struct`` rather than
``np.frombuffer``: for <= 64 values, unpack + ``math.isfinite`` + a fresh
array is about twice as fast as frombuffer + copy + ``np.isfinite``.

Layout (all little-endian)::

    magic      2 bytes  b"DL"
    version    u8       3
    kind       u8       1 joint_state, 2 torque_command, 3 epoch
    id_len     u8       1..64
    robot_id   id_len bytes, [A-Za-z0-9_-]
    dof        u16      1..64 (always 1 for epoch)
    seq        u64
    t_sample   f64
    t_send     f64
    applied    i64      joint state: seq of the command applied over the step ending at t_sample, -1 for
                        none; 0 for the other kinds
    source     u64      torque command: the incarnation of the cloud that computed it; 0 for the other kinds
    payload    dof * f64 (q, tau, or [epoch_unix_s])

Every byte of a valid buffer is determined by the decoded message, so
``encode(decode(b)) == b`` for any ``b`` that decodes.
"""

from __future__ import annotations

import math
import re
import struct
from functools import lru_cache
from typing import NamedTuple, Union

import numpy as np

from delaylab.core.messages import JointState, TorqueCommand

MAGIC = b"DL"
VERSION = 3
KIND_JOINT_STATE = 1
KIND_TORQUE_COMMAND = 2
KIND_EPOCH = 3
MAX_DOF = 64
MAX_ROBOT_ID_LEN = 64

_PREFIX = struct.Struct("<2sBBB")
_FIELDS = struct.Struct("<HQddqQ")
_F64 = np.dtype("<f8")
_PAYLOAD = [struct.Struct(f"<{d}d") for d in range(MAX_DOF + 1)]
_ROBOT_ID = re.compile(rb"[A-Za-z0-9_-]{1,%d}" % MAX_ROBOT_ID_LEN)
_U64_MAX = 2**64 - 1
_I64_MAX = 2**63 - 1


class Epoch(NamedTuple):
    """The run's time base, announced by the robot (hello).

    Real-time mode expresses every time as wall clock minus this epoch, so the
    cloud needs it before it can judge the age of any joint state.
    """

    robot_id: str
    seq: int
    t_sample: float  # run time at which the wall clock was read [s]
    t_send: float  # run time at which the message left [s]
    epoch_unix_s: float  # wall-clock instant of run time 0 [s since 1970]


Message = Union[JointState, TorqueCommand, Epoch]


class WireError(ValueError):
    """A buffer or message that is not valid on the wire.

    ``reason`` is a short stable code (``truncated``, ``trailing``, ``magic``,
    ``version``, ``kind``, ``robot_id``, ``dof``, ``seq``, ``applied``, ``source``,
    ``non_finite``, ``type``) so receivers can count drops by cause.
    """

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@lru_cache(maxsize=None)
def _header(id_len: int) -> struct.Struct:
    """Whole header for one robot-id length, so encode is one pack call."""
    return struct.Struct(f"<2sBBB{id_len}sHQddqQ")


def validate_robot_id(robot_id: str) -> bytes:
    """Return the id as bytes, or raise: ids become key-expression chunks, so no '/', '*', '$'."""
    try:
        raw = robot_id.encode("ascii")
    except (AttributeError, UnicodeEncodeError):
        raise WireError("robot_id", f"robot id {robot_id!r} is not ASCII [A-Za-z0-9_-]") from None
    if _ROBOT_ID.fullmatch(raw) is None:
        raise WireError("robot_id", f"robot id {robot_id!r} must be 1..{MAX_ROBOT_ID_LEN} of [A-Za-z0-9_-]")
    return raw


def message_size(kind: int, robot_id: str, dof: int) -> int:
    """The length in bytes of every encoded message of ``kind`` for this robot id and dof (an epoch's dof is 1):
    a receiver can refuse any other length before it reads a byte."""
    return _header(len(validate_robot_id(robot_id))).size + 8 * (1 if kind == KIND_EPOCH else dof)


def encode(msg: Message) -> bytes:
    """Serialise a message; refuses anything :func:`decode` would reject."""
    applied = source = 0
    if isinstance(msg, JointState):
        kind, values, applied = KIND_JOINT_STATE, msg.q, msg.applied
        if not isinstance(applied, (int, np.integer)) or not -1 <= applied <= _I64_MAX:
            raise WireError("applied", f"applied command seq {applied!r} is not -1..2^63-1")
    elif isinstance(msg, TorqueCommand):
        kind, values, source = KIND_TORQUE_COMMAND, msg.tau, msg.source
        if not isinstance(source, (int, np.integer)) or not 0 <= source <= _U64_MAX:
            raise WireError("source", f"source {source!r} is not a u64")
    elif isinstance(msg, Epoch):
        kind, values = KIND_EPOCH, (msg.epoch_unix_s,)
    else:
        raise WireError("type", f"cannot encode {type(msg).__name__}")
    rid = validate_robot_id(msg.robot_id)
    arr = np.ascontiguousarray(values, dtype=_F64)
    if arr.ndim != 1 or not 1 <= arr.shape[0] <= MAX_DOF:
        raise WireError("dof", f"payload shape {arr.shape} is not (1..{MAX_DOF},)")
    payload = arr.tobytes()
    if not all(map(math.isfinite, _PAYLOAD[arr.shape[0]].unpack(payload))):
        raise WireError("non_finite", "payload has NaN or inf")
    t_sample, t_send = float(msg.t_sample), float(msg.t_send)
    if not (math.isfinite(t_sample) and math.isfinite(t_send)):
        raise WireError("non_finite", f"times t_sample={t_sample} t_send={t_send}")
    seq = msg.seq
    if not isinstance(seq, (int, np.integer)) or not 0 <= seq <= _U64_MAX:
        raise WireError("seq", f"seq {seq!r} is not a u64")
    head = _header(len(rid)).pack(
        MAGIC, VERSION, kind, len(rid), rid, arr.shape[0], int(seq), t_sample, t_send, int(applied), int(source)
    )
    return head + payload


def decode(
    buf: bytes, *, expected_robot_id: str | None = None, expected_dof: int | None = None
) -> Message:
    """Parse and fully validate one buffer; raises :class:`WireError` on any defect.

    ``expected_dof`` applies to joint states and torque commands, not to epochs.
    """
    n = len(buf)
    if n < _PREFIX.size:
        raise WireError("truncated", f"{n} bytes, header needs {_PREFIX.size}")
    magic, version, kind, id_len = _PREFIX.unpack_from(buf, 0)
    if magic != MAGIC:
        raise WireError("magic", f"magic {magic!r}")
    if version != VERSION:
        raise WireError("version", f"version {version}, expected {VERSION}")
    if not KIND_JOINT_STATE <= kind <= KIND_EPOCH:
        raise WireError("kind", f"kind {kind}")
    if not 1 <= id_len <= MAX_ROBOT_ID_LEN:
        raise WireError("robot_id", f"robot id length {id_len}")
    off = _PREFIX.size + id_len
    if n < off + _FIELDS.size:
        raise WireError("truncated", f"{n} bytes, header needs {off + _FIELDS.size}")
    rid = bytes(buf[_PREFIX.size : off])
    if _ROBOT_ID.fullmatch(rid) is None:
        raise WireError("robot_id", f"robot id {rid!r} has characters outside [A-Za-z0-9_-]")
    robot_id = rid.decode("ascii")
    dof, seq, t_sample, t_send, applied, source = _FIELDS.unpack_from(buf, off)
    if not 1 <= dof <= MAX_DOF or (kind == KIND_EPOCH and dof != 1):
        raise WireError("dof", f"dof {dof} invalid for kind {kind}")
    if applied < -1 or (kind != KIND_JOINT_STATE and applied != 0):
        raise WireError("applied", f"applied {applied} invalid for kind {kind}")
    if kind != KIND_TORQUE_COMMAND and source != 0:
        raise WireError("source", f"source {source} invalid for kind {kind}")
    off += _FIELDS.size
    end = off + 8 * dof
    if n < end:
        raise WireError("truncated", f"{n} bytes, message needs {end}")
    if n > end:
        raise WireError("trailing", f"{n - end} bytes after the message")
    if expected_robot_id is not None and robot_id != expected_robot_id:
        raise WireError("robot_id", f"robot id {robot_id!r}, expected {expected_robot_id!r}")
    if expected_dof is not None and kind != KIND_EPOCH and dof != expected_dof:
        raise WireError("dof", f"dof {dof}, expected {expected_dof}")
    if not (math.isfinite(t_sample) and math.isfinite(t_send)):
        raise WireError("non_finite", f"times t_sample={t_sample} t_send={t_send}")
    floats = _PAYLOAD[dof].unpack_from(buf, off)
    if not all(map(math.isfinite, floats)):
        raise WireError("non_finite", "payload has NaN or inf")
    if kind == KIND_EPOCH:
        return Epoch(robot_id, seq, t_sample, t_send, floats[0])
    values = np.array(floats, dtype=np.float64)
    if kind == KIND_JOINT_STATE:
        return JointState(robot_id, seq, t_sample, t_send, values, applied)
    return TorqueCommand(robot_id, seq, t_sample, t_send, values, source)
