"""Wire format: round trips, a frozen golden encoding, and hostile input."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from delaylab.core.messages import JointState, TorqueCommand
from delaylab.edges.wire import MAX_DOF, Epoch, WireError, decode, encode

GOLDEN_MSG = JointState("r1", 7, 0.5, 0.625, np.array([1.0, -2.0]), 5)
GOLDEN_BYTES = bytes.fromhex(
    "444c"  # magic "DL"
    "03"  # version
    "01"  # kind joint_state
    "02" "7231"  # robot id "r1"
    "0200"  # dof 2
    "0700000000000000"  # seq 7
    "000000000000e03f"  # t_sample 0.5
    "000000000000e43f"  # t_send 0.625
    "0500000000000000"  # applied: command 5
    "0000000000000000"  # source: 0 (joint states have none)
    "000000000000f03f"  # q[0] 1.0
    "00000000000000c0"  # q[1] -2.0
)


def _assert_same(a, b) -> None:
    assert type(a) is type(b)
    for x, y in zip(a, b):
        if isinstance(x, np.ndarray):
            assert x.dtype == np.float64 and x.shape == y.shape
            assert x.tobytes() == np.asarray(y, dtype=np.float64).tobytes()
        else:
            assert x == y and type(x) is type(y)


def _samples(rng: np.random.Generator) -> list:
    msgs = []
    for dof in range(1, 8):
        q = rng.normal(size=dof) * 10.0
        msgs.append(JointState("panda_01", int(rng.integers(0, 2**63)), 1.5, 1.5001, q))
        msgs.append(TorqueCommand("cloud-A", dof, -0.0, 3.25, -q, int(rng.integers(0, 2**63)) * 2 + 1))
    msgs.append(Epoch("r", 0, 0.0, 0.001, 1_700_000_000.123456))
    msgs.append(JointState("x" * 64, 2**64 - 1, -1e300, 5e-324, np.full(MAX_DOF, -0.0)))
    return msgs


def test_golden_bytes_are_frozen():
    assert encode(GOLDEN_MSG) == GOLDEN_BYTES
    _assert_same(decode(GOLDEN_BYTES), GOLDEN_MSG)


@pytest.mark.parametrize("dof", range(1, 8))
def test_round_trip_each_kind(dof):
    rng = np.random.default_rng(dof)
    q = rng.uniform(-np.pi, np.pi, size=dof)
    for msg in (
        JointState("robot_1", 41, 0.002 * dof, 0.0021 * dof, q),
        TorqueCommand("robot_1", 42, 0.004, 0.0045, q * 87.0, 1_700_000_000_123_456_789),
    ):
        buf = encode(msg)
        assert len(buf) == 2 + 1 + 1 + 1 + 7 + 2 + 8 + 8 + 8 + 8 + 8 + 8 * dof  # ..., t_send, applied, source, payload
        out = decode(buf, expected_robot_id="robot_1", expected_dof=dof)
        _assert_same(out, msg)
        field = out[4]
        field[0] = 123.0  # decoded arrays must be writable and not alias the buffer
        assert decode(buf)[4][0] != 123.0


def test_epoch_round_trip_ignores_expected_dof():
    msg = Epoch("robot_1", 3, 0.25, 0.26, 1_712_345_678.5)
    out = decode(encode(msg), expected_robot_id="robot_1", expected_dof=7)
    _assert_same(out, msg)


def test_extreme_values_round_trip_bit_exact():
    for msg in _samples(np.random.default_rng(0)):
        _assert_same(decode(encode(msg)), msg)


def _reason(buf: bytes, **kw) -> str:
    with pytest.raises(WireError) as exc:
        decode(buf, **kw)
    assert isinstance(exc.value, ValueError)
    return exc.value.reason


def test_each_defect_has_its_reason():
    g = GOLDEN_BYTES
    assert _reason(b"") == "truncated"
    assert _reason(g[:4]) == "truncated"
    assert _reason(g[:-1]) == "truncated"
    assert _reason(g[:20]) == "truncated"
    assert _reason(g + b"\x00") == "trailing"
    assert _reason(b"XL" + g[2:]) == "magic"
    assert _reason(g[:2] + b"\x02" + g[3:]) == "version"
    assert _reason(g[:2] + b"\x04" + g[3:]) == "version"
    assert _reason(g[:3] + b"\x00" + g[4:]) == "kind"
    assert _reason(g[:3] + b"\x04" + g[4:]) == "kind"
    assert _reason(g[:4] + b"\x00" + g[5:]) == "robot_id"
    assert _reason(g[:4] + b"\x41" + g[5:]) == "robot_id"  # length 65
    assert _reason(g[:5] + b"r/" + g[7:]) == "robot_id"
    assert _reason(g[:5] + b"r\xc3" + g[7:]) == "robot_id"
    assert _reason(g, expected_robot_id="r2") == "robot_id"
    assert _reason(g[:7] + b"\x00\x00" + g[9:]) == "dof"
    assert _reason(g[:7] + b"\x41\x00" + g[9:] + bytes(8 * 63)) == "dof"
    assert _reason(g, expected_dof=3) == "dof"
    nan = struct.pack("<d", float("nan"))
    inf = struct.pack("<d", float("inf"))
    assert _reason(g[:17] + nan + g[25:]) == "non_finite"  # t_sample
    assert _reason(g[:25] + inf + g[33:]) == "non_finite"  # t_send
    assert _reason(g[:-8] + nan) == "non_finite"  # payload
    assert _reason(g[:33] + struct.pack("<q", -2) + g[41:]) == "applied"  # below -1
    assert decode(g[:33] + struct.pack("<q", -1) + g[41:]).applied == -1  # none applied
    torque = encode(TorqueCommand("r1", 0, 0.0, 0.0, np.zeros(2)))
    assert _reason(torque[:33] + struct.pack("<q", 3) + torque[41:]) == "applied"  # only joint states have one
    assert _reason(g[:41] + struct.pack("<Q", 3) + g[49:]) == "source"  # only torque commands have one
    assert decode(torque[:41] + struct.pack("<Q", 2**64 - 1) + torque[49:]).source == 2**64 - 1
    epoch = encode(Epoch("r1", 0, 0.0, 0.0, 1.0))
    assert _reason(epoch[:7] + b"\x02\x00" + epoch[9:] + bytes(8)) == "dof"
    assert _reason(epoch[:-8] + inf) == "non_finite"


def test_encode_refuses_what_decode_would_reject():
    q = np.zeros(3)
    bad = [
        (JointState("a/b", 0, 0.0, 0.0, q), "robot_id"),
        (JointState("", 0, 0.0, 0.0, q), "robot_id"),
        (JointState("é", 0, 0.0, 0.0, q), "robot_id"),
        (JointState("r" * 65, 0, 0.0, 0.0, q), "robot_id"),
        (JointState("r", -1, 0.0, 0.0, q), "seq"),
        (JointState("r", 2**64, 0.0, 0.0, q), "seq"),
        (JointState("r", 0, float("nan"), 0.0, q), "non_finite"),
        (JointState("r", 0, 0.0, 0.0, np.array([0.0, np.inf])), "non_finite"),
        (JointState("r", 0, 0.0, 0.0, np.zeros(0)), "dof"),
        (JointState("r", 0, 0.0, 0.0, np.zeros(65)), "dof"),
        (JointState("r", 0, 0.0, 0.0, np.zeros((2, 2))), "dof"),
        (Epoch("r", 0, 0.0, 0.0, float("inf")), "non_finite"),
        (TorqueCommand("r", 0, 0.0, 0.0, q, -1), "source"),
        (TorqueCommand("r", 0, 0.0, 0.0, q, 2**64), "source"),
        (("r", 0, 0.0, 0.0, q), "type"),
    ]
    for msg, reason in bad:
        with pytest.raises(WireError) as exc:
            encode(msg)
        assert exc.value.reason == reason, msg


def test_decode_accepts_bytes_like_buffers():
    _assert_same(decode(bytearray(GOLDEN_BYTES)), GOLDEN_MSG)
    _assert_same(decode(memoryview(GOLDEN_BYTES)), GOLDEN_MSG)
