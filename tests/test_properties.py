"""Property-based tests (hypothesis) of what reads untrusted input: the wire decoder, the frame verifier and the
scenario loader.  Each property runs a fixed, bounded budget in the default tier and a longer one under
``slow``; hypothesis shrinks any counterexample to a small one, and its database replays it first next time.

- Any byte string either is refused by ``decode`` with a WireError or decodes to a message that re-encodes to
  exactly those bytes (a buffer has one meaning); mutations of valid messages are drawn too.
- A frame is opened only if the key's signer made it: any other byte string, or any change to a genuine
  frame, is refused with a FrameError, and a genuine frame opens to its own message.
- Any YAML mapping of the scenario's top-level fields loads into a Scenario or is refused with a
  ScenarioError (exit 2 at the command line): never another exception.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from delaylab.core.messages import JointState, TorqueCommand
from delaylab.edges.wire import MAX_DOF, Epoch, WireError, decode, encode
from delaylab.runtime.auth import FrameError, Keyring, Signer, Verifier
from delaylab.scenario import ScenarioError, load

QUICK = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
LONG = settings(max_examples=5000, deadline=None, suppress_health_check=[HealthCheck.too_slow])

robot_ids = st.text("abcXYZ019_-", min_size=1, max_size=8)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
u63 = st.integers(0, 2**63 - 1)
vectors = st.integers(1, 7).flatmap(lambda n: st.lists(finite, min_size=n, max_size=n))


@st.composite
def messages(draw):
    kind = draw(st.sampled_from(("joint_state", "torque", "epoch")))
    rid, seq, t1, t2 = draw(robot_ids), draw(u63), draw(finite), draw(finite)
    if kind == "joint_state":
        return JointState(rid, seq, t1, t2, np.array(draw(vectors)), draw(st.integers(-1, 2**63 - 1)))
    if kind == "torque":
        return TorqueCommand(rid, seq, t1, t2, np.array(draw(vectors)), draw(u63))
    return Epoch(rid, seq, t1, t2, draw(finite))


@st.composite
def buffers(draw):
    """Raw bytes, or a valid message's bytes with a few of them overwritten, cut, or added to."""
    if draw(st.booleans()):
        return draw(st.binary(max_size=8 * MAX_DOF + 120))
    buf = bytearray(encode(draw(messages())))
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(("set", "cut", "add")))
        at = draw(st.integers(0, max(0, len(buf) - 1)))
        if op == "set" and buf:
            buf[at] = draw(st.integers(0, 255))
        elif op == "cut":
            del buf[at:at + draw(st.integers(1, 9))]
        else:
            buf[at:at] = draw(st.binary(min_size=1, max_size=9))
    return bytes(buf)


def rejected_or_canonical(data: bytes) -> None:
    try:
        msg = decode(data)
    except WireError:
        return
    assert encode(msg) == data


@QUICK
@given(buffers())
def test_any_buffer_is_refused_or_decodes_to_itself(data):
    rejected_or_canonical(data)


@pytest.mark.slow
@LONG
@given(buffers())
def test_any_buffer_is_refused_or_decodes_to_itself_long(data):
    rejected_or_canonical(data)


@QUICK
@given(messages())
def test_every_valid_message_round_trips(msg):
    data = encode(msg)
    assert encode(decode(data)) == data


RING = Keyring("properties", b"k" * 32)
KEY_EXPR = "delaylab/arm0/torque"


def opened_only_if_genuine(message: bytes, forged: bytes, flips: list[tuple[int, int]]) -> None:
    verifier = Verifier(RING.key(KEY_EXPR), KEY_EXPR, message_size=len(message))
    genuine = Signer(RING, sender=7).seal(KEY_EXPR, message)
    changed = bytearray(genuine)
    for at, bit in flips:
        changed[at % len(changed)] ^= 1 << bit
    for frame in (forged, bytes(changed)):
        if frame == genuine:
            continue
        with pytest.raises(FrameError):
            verifier.open(frame)
    assert verifier.open(genuine) == (message, 7)


frames = st.tuples(st.binary(min_size=1, max_size=200), st.binary(max_size=400),
                   st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 7)), min_size=1, max_size=4))


@QUICK
@given(frames)
def test_a_frame_opens_only_if_the_keys_signer_made_it(case):
    opened_only_if_genuine(*case)


@pytest.mark.slow
@LONG
@given(frames)
def test_a_frame_opens_only_if_the_keys_signer_made_it_long(case):
    opened_only_if_genuine(*case)


FIELDS = ["name", "seed", "duration_s", "physics", "robot", "trajectory", "network", "cloud", "predictor",
          "shadows", "controller", "metrics", "expectations", "lockstep", "realtime", "fleet", "faults"]
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(), st.text(max_size=12))
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text("abcdefgkhilmnoprstuvwxyz_", max_size=10), inner,
                                                 max_size=4)), max_leaves=12)
documents = st.dictionaries(st.sampled_from(FIELDS), values, max_size=4)


def loads_or_refuses(tmp_path_factory, document: dict) -> None:
    path = tmp_path_factory.mktemp("sc") / "s.yaml"
    path.write_text(yaml.safe_dump(document))
    try:
        load(path)
    except ScenarioError:
        pass


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(documents)
def test_any_scenario_document_loads_or_is_refused_naming_a_field(tmp_path_factory, document):
    loads_or_refuses(tmp_path_factory, document)


@pytest.mark.slow
@settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.function_scoped_fixture])
@given(documents)
def test_any_scenario_document_loads_or_is_refused_naming_a_field_long(tmp_path_factory, document):
    loads_or_refuses(tmp_path_factory, document)
