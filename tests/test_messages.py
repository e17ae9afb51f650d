"""The mesh message schema: every type round-trips; anything malformed is a typed error naming the
message type and the field, never a crash."""

from __future__ import annotations

import json
import math
import re
import types
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.messages import (
    MAX_TIME_S,
    MESSAGE_TAGS,
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    Claim,
    ClaimRecord,
    Command,
    Decoder,
    MalformedMessage,
    MarketState,
    MessageError,
    PlanLeg,
    PlanSummary,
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
maybe_inf = st.one_of(st.floats(min_value=-MAX_TIME_S, max_value=MAX_TIME_S),
                      st.sampled_from([math.inf, -math.inf]))  # a price or a bid
PRICES = {"price_s", "bid_s"}  # the only fields that may be infinite


def strategy_for(hint: Any, inf_ok: bool = False) -> st.SearchStrategy[Any]:
    origin = get_origin(hint)
    if origin is Annotated:
        base, meta = get_args(hint)[:2]
        if base is float:  # the field's range
            return st.floats(min_value=meta.ge, max_value=meta.le)
        return strategy_for(base, inf_ok)
    if hint is str:
        return ids
    if hint is int:
        return st.integers(0, 2**53)
    if hint is float:
        assert inf_ok, "every float of the schema but prices has a range"
        return maybe_inf
    if hint is bool:
        return st.booleans()
    if hint is bytes:
        return st.binary(max_size=64)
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
    if isinstance(hint, type) and issubclass(hint, msgspec.Struct):
        return struct_strategy(hint)
    raise AssertionError(f"no strategy for {hint!r}")


def struct_strategy(cls: Any) -> st.SearchStrategy[Any]:
    kwargs = {f.name: strategy_for(f.type, f.name in PRICES) for f in msgspec.structs.fields(cls)}
    return st.builds(cls, **kwargs)


@pytest.mark.parametrize("name", sorted(MESSAGE_TYPES))
def test_every_message_type_round_trips(name: str) -> None:
    cls = MESSAGE_TYPES[name]

    @settings(max_examples=40, deadline=None)
    @given(struct_strategy(cls))
    def check(msg: Any) -> None:
        data = encode(msg)
        assert decode(data) == msg
        version, body = msgspec.msgpack.decode(data)
        assert version == SCHEMA_VERSION and body[0] == MESSAGE_TAGS[name] and type_name(msg) == name

    check()


def sample() -> MarketState:
    return MarketState(
        "U1", 7, 12.5,
        (TaskRecord("D1", "U1", 2, 3, "U2", math.inf, "open"),
         TaskRecord("D2", "U3", 0, 1, "U3", -math.inf, "locked")),
        (ClaimRecord("D1", "U1", 2, "U4", 31.5, 12.0),),
        (TaskInfo("D1", (1.0, 2.0, 3.0), frozenset({"rgb", "ir"}), 80.0, 60.0, "U1", 10.0),),
    )


def wire(msg: Any) -> list[Any]:
    """The frame as plain MessagePack values: ``[version, [tag, sender, seq, sent_s, ...]]``."""
    out: list[Any] = msgspec.msgpack.decode(encode(msg))
    return out


def test_the_wire_form_is_a_versioned_array_of_the_fields_in_order() -> None:
    version, body = wire(sample())
    assert version == SCHEMA_VERSION == 2
    assert body[:4] == [MESSAGE_TAGS["market_state"], "U1", 7, 12.5]
    records, claims, tasks = body[4:]
    assert records[0] == ["D1", "U1", 2, 3, "U2", math.inf, "open"]  # infinities travel as doubles
    assert records[1][5] == -math.inf
    assert claims == [["D1", "U1", 2, "U4", 31.5, 12.0]]
    assert tasks[0][:3] == ["D1", [1.0, 2.0, 3.0], ["ir", "rgb"]]  # a set is a sorted array
    # far smaller than the same message with its field names in it
    assert len(encode(sample())) < len(json.dumps(msgspec.to_builtins(sample())))


def test_the_same_message_always_encodes_to_the_same_bytes() -> None:
    """Signatures cover the encoded bytes: a set's order must not depend on the process's hash seed."""
    info = TaskInfo("D1", (1.0, 2.0, 3.0), frozenset({"z", "rgb", "ir", "a"}), 80.0, 60.0, "U1", 10.0)
    again = TaskInfo("D1", (1.0, 2.0, 3.0), frozenset(["a", "ir", "rgb", "z"]), 80.0, 60.0, "U1", 10.0)
    assert encode(MarketState("U1", 1, 0.0, (), (), (info,))) == \
        encode(MarketState("U1", 1, 0.0, (), (), (again,)))


def test_a_task_info_comes_from_a_key_target() -> None:
    kt = KeyTarget("D9", (5.0, 6.0, 0.0), frozenset({"rgb"}), 70.0, 45.0)
    info = TaskInfo.from_key_target(kt, "U2", 180.0)
    assert info == TaskInfo("D9", (5.0, 6.0, 0.0), frozenset({"rgb"}), 70.0, 45.0, "U2", 180.0)


def test_recipient_names_the_addressee_of_addressed_messages_only() -> None:
    claim = Claim("U2", 1, 0.0, "U1", ClaimRecord("D1", "U1", 0, "U2", 5.0, 0.0))
    assert recipient(claim) == "U1"
    assert recipient(sample()) is None


@pytest.mark.parametrize(("msg", "field"), [
    (VehicleState("U1", 0, 0.0, 0.0, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0), "position_m[0]"),
    (VehicleState("U1", 0, 0.0, 0.0, (0.0, 0.0, 0.0), (0.0, math.inf, 0.0), 0.0, 0.0), "velocity_m_s[1]"),
    (VehicleState("", 0, 0.0, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0), "sender"),
    (VehicleState("U1", -1, 0.0, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0), "seq"),
    (MarketState("U1", 0, 0.0, (TaskRecord("D1", "U1", 0, 0, "U1", math.nan),), (), ()),
     "records[0].price_s"),
    (Command("gcs", 0, 0.0, "explode", None), "command"),  # type: ignore[arg-type]
])
def test_encode_refuses_what_a_receiver_would_refuse_naming_the_field(msg: Any, field: str) -> None:
    with pytest.raises(MalformedMessage) as got:
        encode(msg)
    assert str(got.value).startswith(f"{type_name(msg)}.{field}: ")


def test_numpy_numbers_travel_as_plain_numbers() -> None:
    st_np = VehicleState("U1", np.int64(3), np.float64(1.5), 1.5,  # type: ignore[arg-type]
                         (np.float64(1.0), np.float32(2.0), 3.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    back = decode(encode(st_np))
    assert back == VehicleState("U1", 3, 1.5, 1.5, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    assert type(back.seq) is int and type(back.position_m[1]) is float  # type: ignore[union-attr]


DELETE = object()


def mutate(frame: list[Any], path: list[int], value: Any) -> bytes:
    """``frame`` with the item at ``path`` replaced (or deleted), re-encoded."""
    target: Any = frame
    for p in path[:-1]:
        target = target[p]
    if value is DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return msgspec.msgpack.encode(frame)


# market_state body: [tag, sender, seq, sent_s, records, claims, tasks]; a record: [task_id, origin, epoch,
# rev, holder, price_s, status]; a task: [task_id, position_m, sensors, radius, time, by, at, ...]
@pytest.mark.parametrize(("path", "value", "error", "names"), [
    ([0], 1, UnsupportedVersion, "version 1"),
    ([0], 3, UnsupportedVersion, "version 3"),
    ([0], "2", MalformedMessage, "frame"),
    ([0], True, MalformedMessage, "frame"),
    ([1, 0], 99, UnknownMessageType, "tag 99"),
    ([1, 0], "market_state", MalformedMessage, "tag"),
    ([1, 1], "", MalformedMessage, "market_state.sender"),
    ([1, 1], None, MalformedMessage, "market_state.sender"),
    ([1, 2], -1, MalformedMessage, "market_state.seq"),
    ([1, 2], 1.5, MalformedMessage, "market_state.seq"),
    ([1, 2], True, MalformedMessage, "market_state.seq"),
    ([1, 3], math.nan, MalformedMessage, "market_state.sent_s: expected a finite number"),
    ([1, 3], math.inf, MalformedMessage, "market_state.sent_s: expected a finite number"),
    ([1, 6], DELETE, MalformedMessage, "market_state: missing field(s) ['tasks']"),
    ([1, 4, 0, 5], math.nan, MalformedMessage, "market_state.records[0].price_s: not a number"),
    ([1, 4, 0, 5], "inf", MalformedMessage, "market_state.records[0].price_s"),
    ([1, 4, 0, 6], "stolen", MalformedMessage, "market_state.records[0].status"),
    ([1, 4, 0, 4], 3, MalformedMessage, "market_state.records[0].holder"),
    ([1, 4, 0], [1, 2], MalformedMessage, "market_state.records[0]"),
    ([1, 4, 0, 6], DELETE, None, ""),  # a trailing field with a default: the default ("open")
    ([1, 4], {"a": 1}, MalformedMessage, "market_state.records"),
    ([1, 5, 0, 4], math.nan, MalformedMessage, "market_state.claims[0].bid_s: not a number"),
    ([1, 6, 0, 1], [1.0, 2.0], MalformedMessage, "market_state.tasks[0].position_m"),
    ([1, 6, 0, 1, 2], math.inf, MalformedMessage, "market_state.tasks[0].position_m[2]"),
    ([1, 6, 0, 2], "rgb", MalformedMessage, "market_state.tasks[0].sensors"),
    ([1, 6, 0, 2, 0], b"rgb", MalformedMessage, "market_state.tasks[0].sensors[0]"),
    ([1, 6, 0], ["D1", [1.0, 2.0, 3.0], ["ir", "rgb"], 80.0, 60.0], MalformedMessage,
     "market_state.tasks[0]: missing field(s) ['discovered_by', 'discovered_at_s']"),
])
def test_each_malformed_field_is_a_typed_error_naming_type_and_field(
    path: list[int], value: Any, error: type[Exception] | None, names: str,
) -> None:
    data = mutate(wire(sample()), path, value)
    if error is None:
        assert decode(data) == sample()
        return
    with pytest.raises(error) as got:
        decode(data)
    assert names in str(got.value)


@pytest.mark.parametrize("data", [
    b"", b"\xff\xfe", b"\xc1", b"\x90", b"*", b"\xc0", b"\xa1x", b"\x92\x02", b"\x92\x02\x90",
    b"\x92\x02\x91\x05", b"\x92\x02\x92\x05\xa2U1",
    b"\x91" * 100_000, b"\x92\x02" + b"\x91" * 100_000, b"\x92\x02" + b"\xdd\xff\xff\xff\xff",
    b"\x92\x02\x94\x01\xa2\xff\xfe\x00\xcb", b" " * (2 << 20),
])
def test_garbage_is_a_typed_error(data: bytes) -> None:
    with pytest.raises(MessageError):
        decode(data)


def test_a_json_message_of_the_previous_wire_format_is_an_unsupported_version() -> None:
    old = b'{"type":"vehicle_state","version":1,"sender":"U1","seq":0,"sent_s":0.0}'
    with pytest.raises(UnsupportedVersion, match="version 1"):
        decode(old)


def test_the_decoder_counts_and_drops_bad_input_and_passes_good() -> None:
    dec = Decoder()
    good = encode(sample())
    frame = wire(sample())
    assert dec.decode(good) == sample()
    assert dec.decode(b"garbage") is None
    assert dec.decode(mutate(wire(sample()), [0], 9)) is None
    assert dec.decode(mutate(frame, [1, 0], 77)) is None
    assert dec.accepted == 1 and dec.dropped_total == 3
    assert dec.dropped == {"MalformedMessage": 1, "UnsupportedVersion": 1, "UnknownMessageType": 1}
    assert dec.last_error is not None and "77" in dec.last_error


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_crash_the_decoder(data: bytes) -> None:
    dec = Decoder()
    out = dec.decode(data)
    assert out is None or type(out) in MESSAGE_TYPES.values()
    assert dec.accepted + dec.dropped_total == 1
    assert "InternalError" not in dec.dropped


packable = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=5)
    | st.binary(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=10,
)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(MESSAGE_TYPES)), st.data())
def test_well_formed_msgpack_of_the_wrong_shape_is_refused_cleanly(name: str, data: st.DataObject) -> None:
    """A valid message with one item anywhere in it replaced by a random MessagePack value: either a
    valid message of that type or a typed error naming that type."""
    msg = data.draw(struct_strategy(MESSAGE_TYPES[name]))
    frame = wire(msg)
    first = data.draw(st.integers(1, len(frame[1]) - 1))  # any field (not the tag)
    path, node = [1, first], frame[1][first]
    while isinstance(node, list) and node and data.draw(st.booleans()):
        i = data.draw(st.integers(0, len(node) - 1))
        path.append(i)
        node = node[i]
    raw = mutate(frame, path, data.draw(packable))
    dec = Decoder()
    out = dec.decode(raw)
    assert "InternalError" not in dec.dropped
    if out is None:
        assert dec.last_error is not None and dec.last_error.startswith(name)
    else:
        assert type(out) is MESSAGE_TYPES[name]


@settings(max_examples=200, deadline=None)
@given(struct_strategy(MarketState), st.data())
def test_corrupting_one_byte_of_a_valid_message_never_crashes(msg: MarketState, data: st.DataObject) -> None:
    raw = bytearray(encode(msg))
    i = data.draw(st.integers(0, len(raw) - 1))
    raw[i] = data.draw(st.integers(0, 255))
    dec = Decoder()
    out = dec.decode(bytes(raw))
    assert "InternalError" not in dec.dropped
    assert out is None or type(out) in MESSAGE_TYPES.values()


def test_a_peer_without_the_newest_trailing_fields_still_decodes_and_a_newer_one_too() -> None:
    state = VehicleState("U2", 4, 10.0, 10.0, (1.0, 2.0, 100.0), (12.0, 0.0, 0.0), 0.0, 0.0,
                         safety_radius_m=30.0, paused=True)
    back = decode(encode(state))
    assert isinstance(back, VehicleState) and back.safety_radius_m == 30.0 and back.paused is True
    version, body = wire(state)
    k = len(VehicleState.__struct_fields__) - VehicleState.__struct_fields__.index("safety_radius_m")
    older = msgspec.msgpack.encode([version, body[:-k]])  # a peer built before these fields existed
    legacy = decode(older)
    assert isinstance(legacy, VehicleState) and legacy.safety_radius_m is None and legacy.paused is None
    newer = msgspec.msgpack.encode([version, [*body, 7.5, "a field added later"]])
    assert decode(newer) == state  # what this build does not know is skipped
    with pytest.raises(MalformedMessage, match=r"vehicle_state: missing field\(s\) \['pitch_rad'"):
        decode(msgspec.msgpack.encode([version, body[:-(k + 1)]]))  # a field without a default is required


def test_a_plan_summary_names_a_bad_leg() -> None:
    legs = (PlanLeg((0.0, 0.0, 100.0), 5.0, "mapping", "A1"),)
    plan = PlanSummary("U1", 1, 0.0, 3, ("A1",), legs, 9.0, 1.0)
    frame = wire(plan)
    frame[1][6][0][2] = "teleport"
    with pytest.raises(MalformedMessage, match=r"^plan_summary\.legs\[0\]\.kind: "):
        decode(msgspec.msgpack.encode(frame))


def _doc_rows(title: str) -> dict[str, str]:
    """``{name: fields cell}`` of the table under ``title`` in docs/mesh.md."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "mesh.md").read_text()
    section = text.split(title, 1)[1]
    rows: dict[str, str] = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and len(cells) >= 2 and cells[-2].startswith("`") and "---" not in line:
            rows[cells[-3].strip("`") if len(cells) == 4 else cells[0].strip("`")] = cells[-1]
        elif rows and not line.startswith("|"):
            break
    return rows


def _documented(cell: str) -> list[tuple[str, bool]]:
    """``(field, has a default)`` in the order a fields cell lists them."""
    fields = re.findall(r"(?:^`|, )(\w+): ([^,`]*(?:\[[^\]]*\])?[^,`]*)", cell)
    return [(name, "=" in typ) for name, typ in fields]


def test_the_wire_format_page_lists_every_type_tag_and_field_in_wire_order() -> None:
    """docs/mesh.md is the contract between companions: it must say what the schema does."""
    types_table = _doc_rows("## Types")
    assert sorted(types_table) == sorted(MESSAGE_TYPES)
    text = (Path(__file__).resolve().parents[1] / "docs" / "mesh.md").read_text()
    for name, cls in MESSAGE_TYPES.items():
        assert re.search(rf"^\| {MESSAGE_TAGS[name]} \| `{name}` \|", text, re.M), name
        fields = msgspec.structs.fields(cls)
        assert [f.name for f in fields[:3]] == ["sender", "seq", "sent_s"]
        assert _documented(types_table[name]) == [(f.name, not f.required) for f in fields[3:]], name
    values = _doc_rows("Nested values:")
    for cls in (TaskInfo, TaskRecord, ClaimRecord, PlanLeg):
        assert _documented(values[cls.__name__]) == [
            (f.name, not f.required) for f in msgspec.structs.fields(cls)], cls.__name__
    assert f"`SCHEMA_VERSION` = **{SCHEMA_VERSION}**" in text


def state_frame() -> list[Any]:
    return wire(VehicleState("U2", 4, 10.0, 10.0, (1.0, 2.0, 100.0), (12.0, 0.0, 0.0), 0.1, 0.0))


# vehicle_state body: [tag, sender, seq, sent_s, t_s, position_m, velocity_m_s, heading_rad, pitch_rad, ...]
@pytest.mark.parametrize(("path", "value", "says"), [
    ([1, 6, 2], -1e308, "vehicle_state.velocity_m_s[2]: expected a finite number within +-1000"),
    ([1, 5, 0], 2e7, "vehicle_state.position_m[0]: expected a finite number within +-1e+07"),
    ([1, 4], 1e11, "vehicle_state.t_s: expected a finite number within +-1e+10"),
    ([1, 7], 1e5, "vehicle_state.heading_rad: expected a finite number within +-10000"),
])
def test_a_number_beyond_what_its_unit_allows_is_refused_naming_field_and_range(
    path: list[int], value: float, says: str,
) -> None:
    """A finite but absurd value (a velocity of -1e308 made a neighbour's speed overflow) never
    reaches the agent."""
    with pytest.raises(MalformedMessage) as got:
        decode(mutate(state_frame(), path, value))
    assert str(got.value) == says


def test_a_finite_price_beyond_the_time_range_is_refused_and_infinite_ones_pass() -> None:
    with pytest.raises(MalformedMessage, match=r"^market_state\.records\[0\]\.price_s: expected \+-inf"):
        decode(mutate(wire(sample()), [1, 4, 0, 5], 1e300))
    back = decode(mutate(wire(sample()), [1, 4, 0, 5], -math.inf))
    assert isinstance(back, MarketState) and back.records[0].price_s == -math.inf


def test_every_float_field_has_the_range_of_its_unit() -> None:
    """Units are in the names (_m, _m_s, _s, _rad): the schema bounds each float by its unit, as
    docs/mesh.md says."""
    bound = {"_m_s": 1000.0, "_m": 1e7, "_s": 1e10, "_rad": 1e4}
    structs = [*MESSAGE_TYPES.values(), TaskInfo, TaskRecord, ClaimRecord, PlanLeg]
    seen = 0
    for cls in structs:
        for f in msgspec.structs.fields(cls):
            hint = f.type
            if get_origin(hint) in (Union, types.UnionType):
                hint = next(a for a in get_args(hint) if a is not type(None))
            leaves = get_args(hint) if get_origin(hint) is tuple else (hint,)
            for leaf in leaves:
                if get_origin(leaf) is not Annotated or get_args(leaf)[0] is not float:
                    continue
                meta = get_args(leaf)[1]
                unit = next((u for u in bound if f.name.endswith(u)), None)
                assert meta.le == -meta.ge == (bound[unit] if unit else 1e12), f"{cls.__name__}.{f.name}"
                seen += 1
            if f.name in PRICES:
                assert hint is float  # unbounded in the type, checked after decoding
    assert seen > 30
