"""The mesh message schema: every type round-trips; anything malformed is a typed error, never a crash."""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from typing import Any, Literal, Union, get_args, get_origin

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    Claim,
    ClaimRecord,
    Decoder,
    MalformedMessage,
    MarketState,
    MessageError,
    TaskInfo,
    TaskRecord,
    UnknownMessageType,
    UnsupportedVersion,
    VehicleState,
    decode,
    encode,
    recipient,
    type_name,
)
from common.types import KeyTarget

ids = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), min_size=1, max_size=8)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
maybe_inf = st.one_of(finite, st.sampled_from([math.inf, -math.inf]))


def strategy_for(hint: Any, inf_ok: bool = False) -> st.SearchStrategy[Any]:
    origin = get_origin(hint)
    if hint is str:
        return ids
    if hint is int:
        return st.integers(0, 2**53)
    if hint is float:
        return maybe_inf if inf_ok else finite
    if hint is bool:
        return st.booleans()
    if origin in (Union, types.UnionType):
        return st.one_of(*[st.none() if a is type(None) else strategy_for(a, inf_ok) for a in get_args(hint)])
    if origin is Literal:
        return st.sampled_from(get_args(hint))
    if origin is frozenset:
        return st.frozensets(strategy_for(get_args(hint)[0]), max_size=3)
    if origin is tuple:
        args = get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(strategy_for(args[0], inf_ok), max_size=3).map(tuple)
        return st.tuples(*[strategy_for(a, inf_ok) for a in args])
    if dataclasses.is_dataclass(hint):
        return dataclass_strategy(hint)
    raise AssertionError(f"no strategy for {hint!r}")


def dataclass_strategy(cls: Any) -> st.SearchStrategy[Any]:
    hints = typing.get_type_hints(cls)
    kwargs = {f.name: strategy_for(hints[f.name], bool(f.metadata.get("inf")))
              for f in dataclasses.fields(cls) if f.name != "version"}
    return st.builds(cls, **kwargs)


@pytest.mark.parametrize("name", sorted(MESSAGE_TYPES))
def test_every_message_type_round_trips(name: str) -> None:
    cls = MESSAGE_TYPES[name]

    @settings(max_examples=40, deadline=None)
    @given(dataclass_strategy(cls))
    def check(msg: Any) -> None:
        data = encode(msg)
        assert decode(data) == msg
        assert json.loads(data)["type"] == name == type_name(msg)
        assert json.loads(data)["version"] == SCHEMA_VERSION

    check()


def sample() -> MarketState:
    return MarketState(
        "U1", 7, 12.5,
        (TaskRecord("D1", "U1", 2, 3, "U2", math.inf, "open"),
         TaskRecord("D2", "U3", 0, 1, "U3", -math.inf, "locked")),
        (ClaimRecord("D1", "U1", 2, "U4", 31.5, 12.0),),
        (TaskInfo("D1", (1.0, 2.0, 3.0), frozenset({"rgb", "ir"}), 80.0, 60.0, "U1", 10.0),),
    )


def test_the_wire_form_is_compact_json_with_infinities_as_strings() -> None:
    data = encode(sample())
    assert b" " not in data
    obj = json.loads(data)  # strict JSON: no Infinity / NaN tokens
    assert obj["records"][0]["price_s"] == "inf" and obj["records"][1]["price_s"] == "-inf"
    assert obj["tasks"][0]["sensors"] == ["ir", "rgb"]


def test_a_task_info_comes_from_a_key_target() -> None:
    kt = KeyTarget("D9", (5.0, 6.0, 0.0), frozenset({"rgb"}), 70.0, 45.0)
    info = TaskInfo.from_key_target(kt, "U2", 180.0)
    assert info == TaskInfo("D9", (5.0, 6.0, 0.0), frozenset({"rgb"}), 70.0, 45.0, "U2", 180.0)


def test_recipient_names_the_addressee_of_addressed_messages_only() -> None:
    claim = Claim("U2", 1, 0.0, "U1", ClaimRecord("D1", "U1", 0, "U2", 5.0, 0.0))
    assert recipient(claim) == "U1"
    assert recipient(sample()) is None


def test_encode_refuses_nan_and_infinity_outside_prices() -> None:
    with pytest.raises(MalformedMessage):
        encode(VehicleState("U1", 0, 0.0, 0.0, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0))
    with pytest.raises(MalformedMessage):
        encode(VehicleState("U1", 0, 0.0, 0.0, (math.inf, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0))


def mutate(obj: dict[str, Any], path: list[Any], value: Any) -> bytes:
    target: Any = obj
    for p in path[:-1]:
        target = target[p]
    if value is DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return json.dumps(obj).encode()


DELETE = object()


@pytest.mark.parametrize(("path", "value", "error"), [
    (["type"], "teleport", UnknownMessageType),
    (["type"], 5, MalformedMessage),
    (["type"], DELETE, MalformedMessage),
    (["version"], 2, UnsupportedVersion),
    (["version"], "1", MalformedMessage),
    (["version"], True, MalformedMessage),
    (["seq"], -1, MalformedMessage),
    (["seq"], 1.5, MalformedMessage),
    (["seq"], True, MalformedMessage),
    (["sender"], "", MalformedMessage),
    (["sender"], None, MalformedMessage),
    (["sent_s"], DELETE, MalformedMessage),
    (["surprise"], 1, MalformedMessage),
    (["records", 0, "price_s"], "NaN", MalformedMessage),
    (["records", 0, "price_s"], "infinite", MalformedMessage),
    (["records", 0, "status"], "stolen", MalformedMessage),
    (["records", 0, "holder"], 3, MalformedMessage),
    (["records", 0], [1, 2], MalformedMessage),
    (["records"], {"a": 1}, MalformedMessage),
    (["tasks", 0, "position_m"], [1.0, 2.0], MalformedMessage),
    (["tasks", 0, "position_m"], [1.0, 2.0, "inf"], MalformedMessage),
    (["tasks", 0, "sensors"], "rgb", MalformedMessage),
    (["claims", 0, "extra"], 0, MalformedMessage),
])
def test_each_malformed_field_is_a_typed_error(path: list[Any], value: Any, error: type[Exception]) -> None:
    data = mutate(json.loads(encode(sample())), path, value)
    with pytest.raises(error):
        decode(data)


@pytest.mark.parametrize("data", [
    b"", b"\xff\xfe", b"[]", b"42", b"null", b'"x"', b"{", b'{"type": "claim"}',
    b'{"type":"vehicle_state","version":1,"sender":"U1","seq":0,"sent_s":NaN}',
    b'{"type":"vehicle_state","version":1,"sender":"U1","seq":0,"sent_s":Infinity}',
    b"[" * 100_000, b" " * (2 << 20),
])
def test_garbage_is_a_typed_error(data: bytes) -> None:
    with pytest.raises(MessageError):
        decode(data)


def test_the_decoder_counts_and_drops_bad_input_and_passes_good() -> None:
    dec = Decoder()
    good = encode(sample())
    assert dec.decode(good) == sample()
    assert dec.decode(b"garbage") is None
    assert dec.decode(good.replace(b'"version":1', b'"version":9')) is None
    assert dec.decode(good.replace(b"market_state", b"market_crash")) is None
    assert dec.accepted == 1 and dec.dropped_total == 3
    assert dec.dropped == {"MalformedMessage": 1, "UnsupportedVersion": 1, "UnknownMessageType": 1}
    assert dec.last_error is not None and "market_crash" in dec.last_error


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_crash_the_decoder(data: bytes) -> None:
    dec = Decoder()
    out = dec.decode(data)
    assert out is None or type(out) in MESSAGE_TYPES.values()
    assert dec.accepted + dec.dropped_total == 1
    assert "InternalError" not in dec.dropped


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=10,
)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(MESSAGE_TYPES)), st.dictionaries(st.text(max_size=10), json_values, max_size=8))
def test_well_formed_json_of_the_wrong_shape_is_refused_cleanly(name: str, fields: dict[str, Any]) -> None:
    obj = {"type": name, "version": 1, **fields}
    dec = Decoder()
    dec.decode(json.dumps(obj).encode())
    assert "InternalError" not in dec.dropped


@settings(max_examples=200, deadline=None)
@given(dataclass_strategy(MarketState), st.data())
def test_corrupting_one_byte_of_a_valid_message_never_crashes(msg: MarketState, data: st.DataObject) -> None:
    raw = bytearray(encode(msg))
    i = data.draw(st.integers(0, len(raw) - 1))
    raw[i] = data.draw(st.integers(0, 255))
    dec = Decoder()
    out = dec.decode(bytes(raw))
    assert "InternalError" not in dec.dropped
    assert out is None or isinstance(out, MarketState) or type(out) in MESSAGE_TYPES.values()


def test_vehicle_state_carries_the_senders_safety_radius_and_older_states_still_decode() -> None:
    import json as _json

    from common.messages import VehicleState, decode, encode

    st = VehicleState("U2", 4, 10.0, 10.0, (1.0, 2.0, 100.0), (12.0, 0.0, 0.0), 0.0, 0.0,
                      safety_radius_m=30.0)
    back = decode(encode(st))
    assert isinstance(back, VehicleState) and back.safety_radius_m == 30.0
    old = _json.loads(encode(st))
    del old["safety_radius_m"]  # a peer built before the field existed
    legacy = decode(_json.dumps(old).encode())
    assert isinstance(legacy, VehicleState) and legacy.safety_radius_m is None
    del old["pitch_rad"]  # a field without a default is still required
    with pytest.raises(MessageError, match="pitch_rad"):
        decode(_json.dumps(old).encode())


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(MESSAGE_TYPES)), st.data())
def test_the_fast_decoder_takes_only_what_the_checking_decoder_takes(name: str, data: st.DataObject) -> None:
    """decode() runs a decoder built per type and falls back to the field-by-field one (which names the
    fault): on valid messages with one field replaced by a random JSON value, both agree (and so do the
    two encoders on the valid message)."""
    from common import messages as m

    cls = MESSAGE_TYPES[name]
    msg = data.draw(dataclass_strategy(cls))
    assert m._fast_enc(cls, False)(msg) == m._enc_obj(msg)  # the encoders agree too
    obj = json.loads(encode(msg))
    obj.pop("type")
    key = data.draw(st.sampled_from(sorted(obj)))
    if data.draw(st.booleans()):
        obj[key] = data.draw(json_values)
    try:
        slow = m._dec_obj(json.loads(json.dumps(obj)), cls, "")
    except m.MessageError:
        slow = None
    try:
        fast = m._fast(cls, False)(obj)
    except Exception:  # noqa: BLE001 - the fast path refuses with anything; decode() then asks the slow one
        fast = None
    if fast is not None:
        assert slow == fast


def test_an_optional_field_left_unset_is_not_on_the_wire_so_an_older_peer_still_decodes_it() -> None:
    bare = VehicleState("U1", 3, 5.0, 5.0, (1.0, 2.0, 100.0), (12.0, 0.0, 0.0), 0.0, 0.0)
    wire = json.loads(encode(bare))
    assert "paused" not in wire and "safety_radius_m" not in wire
    # what a peer built before those fields existed sends decodes to the same state
    assert decode(encode(bare)) == bare
    held = dataclasses.replace(bare, paused=True, safety_radius_m=30.0)
    wire = json.loads(encode(held))
    assert wire["paused"] is True and wire["safety_radius_m"] == 30.0
    assert decode(encode(held)) == held
