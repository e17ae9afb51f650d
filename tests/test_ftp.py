"""MAVLink FTP on the mock autopilot: no files, so every request gets a NAK at once (a ground station that
tries FTP first, as MAVProxy does for parameters, falls back to the parameter protocol without waiting
for its FTP timeout). The payload codec and the server rule are pure; the requester runs on a fake clock
against the real mock's message handler, then over UDP.
"""

from __future__ import annotations

import os
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")

from common.mavproto import (  # noqa: E402
    FTP_PAYLOAD_BYTES,
    FtpError,
    FtpOpcode,
    FtpPayload,
    FtpRequester,
    Msg,
    Timing,
    ftp_reply_without_files,
)
from common.scenario import resolve_scenario  # noqa: E402
from mavlink_io import Link, MavlinkClient  # noqa: E402
from mavlink_io.codec import MAVLink, from_pymavlink, to_pymavlink  # noqa: E402
from sitl_mock.autopilot import Autopilot  # noqa: E402
from sitl_mock.server import MockAutopilot, free_udp_port  # noqa: E402

SCENARIO = resolve_scenario("paper-4x12")
GCS = (245, 190)


@given(seq=st.integers(0, 0xFFFF), session=st.integers(0, 255), opcode=st.integers(0, 255),
       offset=st.integers(0, 2**32 - 1), data=st.binary(max_size=239))
def test_the_payload_packs_to_251_bytes_and_back(seq: int, session: int, opcode: int, offset: int,
                                                 data: bytes) -> None:
    p = FtpPayload(seq=seq, opcode=opcode, session=session, size=len(data), offset=offset, data=data)
    raw = p.pack()
    assert len(raw) == FTP_PAYLOAD_BYTES and all(0 <= b <= 255 for b in raw)
    assert FtpPayload.unpack(raw) == p


def test_a_payload_shorter_than_its_header_is_refused() -> None:
    with pytest.raises(ValueError, match="shorter than its header"):
        FtpPayload.unpack(b"\x00" * 11)


EXPECTED = {
    FtpOpcode.OPEN_FILE_RO: FtpError.FILE_NOT_FOUND,  # MAVProxy's @PARAM/param.pck
    FtpOpcode.LIST_DIRECTORY: FtpError.FILE_NOT_FOUND,
    FtpOpcode.CALC_FILE_CRC32: FtpError.FILE_NOT_FOUND,
    FtpOpcode.READ_FILE: FtpError.INVALID_SESSION,
    FtpOpcode.BURST_READ_FILE: FtpError.INVALID_SESSION,
    FtpOpcode.TERMINATE_SESSION: FtpError.INVALID_SESSION,
    FtpOpcode.CREATE_FILE: FtpError.FILE_PROTECTED,
    77: FtpError.UNKNOWN_COMMAND,  # an opcode this server does not know (e.g. a newer one)
}


@pytest.mark.parametrize(("opcode", "error"), list(EXPECTED.items()))
def test_a_server_without_files_naks_with_the_spec_error(opcode: int, error: FtpError) -> None:
    req = FtpPayload(seq=41, opcode=opcode, session=3, size=5, data=b"/root")
    reply = ftp_reply_without_files(req)
    assert reply is not None and reply.opcode == FtpOpcode.NAK and reply.error is error
    assert reply.seq == 42 and reply.req_opcode == opcode and reply.session == 3 and reply.size == 1
    assert ftp_reply_without_files(req) == reply  # a repeated request gets the same answer


def test_reset_sessions_is_acked_replies_are_not_answered_and_seq_wraps() -> None:
    ack = ftp_reply_without_files(FtpPayload(seq=0xFFFF, opcode=FtpOpcode.RESET_SESSIONS))
    assert ack is not None and ack.opcode == FtpOpcode.ACK and ack.seq == 0 and ack.error is None
    for opcode in (FtpOpcode.ACK, FtpOpcode.NAK):
        assert ftp_reply_without_files(FtpPayload(seq=1, opcode=opcode)) is None


def _wire(msg: Msg, src: tuple[int, int]) -> Any:
    """Through the codec and back, so the message carries its source ids as on the wire."""
    frame = to_pymavlink(msg).pack(MAVLink(None, *src))
    return MAVLink(None).parse_buffer(frame)[0]


def test_the_requester_gets_the_mocks_nak_after_a_lost_request_on_a_fake_clock() -> None:
    ap = Autopilot(SCENARIO.vehicle("U1"), 1, SCENARIO.origin)
    m = FtpRequester(FtpOpcode.OPEN_FILE_RO, "@PARAM/param.pck?withdefaults=1", target_system=1, seq=9,
                     own_system=GCS[0], timing=Timing(timeout_s=1.0, retries=3))
    first = m.poll(0.0)
    assert [x.name for x in first] == ["FILE_TRANSFER_PROTOCOL"]  # ... lost on the way
    assert m.poll(0.5) == [] and m.next_deadline() == pytest.approx(1.0)
    again = m.poll(1.0)
    assert again == first  # resent with the same sequence number, as the spec asks
    replies = ap.handle(_wire(again[0], GCS), 1.0)
    assert len(replies) == 1 and replies[0].target_system == GCS[0] and replies[0].target_component == GCS[1]
    m.feed(from_pymavlink(_wire_back(replies[0], ap)), 1.02)
    assert m.done and m.result is not None and m.result.error is FtpError.FILE_NOT_FOUND
    assert m.result.timeouts == 1 and m.result.elapsed_s == pytest.approx(1.02)
    assert ap.counters.ftp_replies == 1


def _wire_back(m: Any, ap: Autopilot) -> Any:
    return MAVLink(None).parse_buffer(ap.encode(m))[0]


def test_the_requester_ignores_other_replies_and_times_out_without_one() -> None:
    m = FtpRequester(FtpOpcode.LIST_DIRECTORY, "/", target_system=1, seq=5, own_system=GCS[0],
                     timing=Timing(timeout_s=1.0, retries=1))
    m.poll(0.0)
    stale = FtpPayload(seq=3, opcode=FtpOpcode.NAK, req_opcode=FtpOpcode.LIST_DIRECTORY, size=1, data=b"\x0a")
    m.feed(Msg("FILE_TRANSFER_PROTOCOL", {"target_system": GCS[0], "payload": stale.pack()}, 1, 1), 0.1)
    assert not m.done and m.ignored == 1  # the answer to another request
    m.poll(1.0)
    m.poll(2.0)
    assert m.done and m.result is not None and m.result.reply is None and m.result.timeouts == 1


@pytest.mark.integration
@pytest.mark.parametrize(("opcode", "path"), [(FtpOpcode.OPEN_FILE_RO, "@PARAM/param.pck?withdefaults=1"),
                                              (FtpOpcode.LIST_DIRECTORY, "/")])
def test_the_mock_naks_an_ftp_request_over_udp_before_the_first_resend(opcode: int, path: str) -> None:
    port = free_udp_port()
    with MockAutopilot(SCENARIO.vehicle("U1"), origin=SCENARIO.origin,
                       listen=f"udpin:127.0.0.1:{port}") as mock, Link(f"udpout:127.0.0.1:{port}") as link:
        client = MavlinkClient(link)
        assert client.wait_heartbeat(10.0) == 1
        m = FtpRequester(opcode, path, target_system=1, own_system=link.system_id,
                         timing=Timing(timeout_s=10.0, retries=0))  # one try: a NAK, not silence
        client.run(m)
        assert m.result is not None and m.result.reply is not None and m.result.timeouts == 0
        assert m.result.error is FtpError.FILE_NOT_FOUND
        with mock.lock:
            assert mock.ap.counters.ftp_replies == 1
