"""The pymavlink transport over real UDP on 127.0.0.1: codec, link specs, signing, tlog, malformed input,
and the client's blocking helpers against the scripted vehicle of ``test_mavproto`` behind a lossy relay.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from lossy_proxy import LossyProxy
from test_mavproto import Vehicle, items_of

from common.mavproto import Msg, Timing
from common.mission import missions_match
from mavlink_io import LinkSpecError, MavlinkClient, UdpLink, parse_link
from mavlink_io.codec import MAVLink, from_pymavlink, to_pymavlink

pytestmark = pytest.mark.integration

SIGNING_KEY = bytes(range(32))


def test_codec_round_trips_a_mission_item_through_mavlink2_bytes() -> None:
    item = items_of(1)[0]
    msg = Msg("MISSION_ITEM_INT", item.to_fields(1, 1))
    frame = to_pymavlink(msg).pack(MAVLink(None, 245, 190))
    assert frame[0] == 0xFD  # MAVLink 2
    back = from_pymavlink(MAVLink(None, 1, 1).parse_buffer(frame)[0])
    assert back.name == "MISSION_ITEM_INT" and (back.src_system, back.src_component) == (245, 190)
    assert back["x"] == item.x and back["mission_type"] == 0 and math.isnan(back["param4"])


def test_codec_refuses_unknown_messages_and_fields() -> None:
    with pytest.raises(KeyError):
        to_pymavlink(Msg("NOT_A_MESSAGE"))
    with pytest.raises(KeyError, match="colour"):
        to_pymavlink(Msg("HEARTBEAT", {"colour": 3}))


@pytest.mark.parametrize("spec", ["udpx:127.0.0.1:5", "udpin:127.0.0.1", "udpout:host:notaport",
                                  "udpout:127.0.0.1:0", "tcp:127.0.0.1:0", "serial:", "14540"])
def test_bad_link_specs_are_refused_with_the_spec_named(spec: str) -> None:
    with pytest.raises(LinkSpecError, match="link"):
        parse_link(spec)


def test_link_specs_accept_both_spellings() -> None:
    assert str(parse_link("udpin://127.0.0.1:14540")) == "udpin:127.0.0.1:14540"
    assert parse_link("udpout:localhost:14550").port == 14550


class UdpVehicle:
    """The scripted vehicle on its own UDP link (udpout to the GCS), with a 5 Hz heartbeat."""

    def __init__(self, gcs_port: int, *, key: bytes | None = None, system_id: int = 1) -> None:
        self.link = UdpLink(f"udpout:127.0.0.1:{gcs_port}", system_id=system_id, component_id=1,
                            signing_key=key)
        self.vehicle = Vehicle()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hb:
                next_hb = time.monotonic() + 0.2
                self.link.send(Msg("HEARTBEAT", {"type": 1, "autopilot": 12, "base_mode": 1,
                                                 "custom_mode": 4 << 16 | 3 << 24, "system_status": 3,
                                                 "mavlink_version": 3}))
            for msg in self.link.receive(0.02):
                for reply in self.vehicle.handle(msg):
                    self.link.send(reply)

    def __enter__(self) -> UdpVehicle:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.link.close()


@pytest.fixture
def gcs_link(tmp_path: Path) -> Iterator[UdpLink]:
    with UdpLink("udpin:127.0.0.1:0", tlog=tmp_path / "gcs.tlog") as link:
        yield link


def test_client_uploads_and_downloads_over_udp_and_learns_the_vehicle(gcs_link: UdpLink) -> None:
    with UdpVehicle(gcs_link.local_address[1]) as v:
        client = MavlinkClient(gcs_link)
        assert client.wait_heartbeat(timeout_s=5) == 1
        items = items_of(12)
        up = client.upload_mission(items)
        assert up.ok and missions_match(items, v.vehicle.mission)
        down = client.download_mission()
        assert down.ok and missions_match(items, down.items)
        assert client.telemetry().flight_mode == "AUTO.LOITER"
        assert client.arm().ok and client.start_mission().ok


def test_upload_and_download_over_udp_survive_ten_percent_loss_both_ways(gcs_link: UdpLink) -> None:
    proxy = LossyProxy(("127.0.0.1", 0), gcs_link.local_address, loss=0.1, seed=3)
    with proxy, UdpVehicle(proxy.listen_address[1]) as v:
        client = MavlinkClient(gcs_link, timing=Timing(timeout_s=0.2, retries=8))
        client.wait_heartbeat(timeout_s=5)
        items = items_of(30)
        up = client.upload_mission(items)
        down = client.download_mission()
    assert up.ok and down.ok
    assert missions_match(items, down.items) and missions_match(items, v.vehicle.mission)
    assert proxy.stats.to_target.dropped > 0 and proxy.stats.from_target.dropped > 0


def test_tlog_records_timestamped_mavlink2_frames_both_ways(gcs_link: UdpLink, tmp_path: Path) -> None:
    with UdpVehicle(gcs_link.local_address[1]):
        client = MavlinkClient(gcs_link)
        client.wait_heartbeat(timeout_s=5)
        client.pump(0.3)
    gcs_link.close()
    data = (tmp_path / "gcs.tlog").read_bytes()
    parser = MAVLink(None, 0, 0)
    names, t0 = [], time.time()
    while data:
        (usec,) = struct.unpack(">Q", data[:8])
        assert abs(usec / 1e6 - t0) < 60
        length = data[9] + 12  # MAVLink 2: header 10 + payload + crc 2 (unsigned)
        names.append(from_pymavlink(parser.parse_buffer(data[8:8 + length])[0]).name)
        data = data[8 + length:]
    assert "HEARTBEAT" in names and len(names) >= 2


def test_signed_link_talks_to_a_vehicle_with_the_same_key() -> None:
    with UdpLink("udpin:127.0.0.1:0", signing_key=SIGNING_KEY) as link, \
            UdpVehicle(link.local_address[1], key=SIGNING_KEY) as v:
        client = MavlinkClient(link)
        client.wait_heartbeat(timeout_s=5)
        assert client.upload_mission(items_of(3)).ok and len(v.vehicle.mission) == 3
        assert link.malformed == 0


def test_signed_link_drops_unsigned_and_wrongly_signed_frames_and_counts_them() -> None:
    with UdpLink("udpin:127.0.0.1:0", signing_key=SIGNING_KEY) as link, \
            UdpVehicle(link.local_address[1]), UdpVehicle(link.local_address[1], key=bytes(32), system_id=2):
        client = MavlinkClient(link)
        with pytest.raises(Exception, match="no heartbeat"):
            client.wait_heartbeat(timeout_s=0.8)
        assert link.malformed >= 4 and link.received == 0


def test_garbage_datagrams_are_counted_not_raised(gcs_link: UdpLink) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(b"\x00\x01garbage", gcs_link.local_address)
        bad_crc = b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00" + b"\x00" * 11
        s.sendto(bad_crc, gcs_link.local_address)
        time.sleep(0.1)
        assert gcs_link.receive(0.2) == []
    assert gcs_link.malformed >= 2


def test_a_datagram_with_a_bad_frame_gives_the_good_ones_and_counts_the_bad(gcs_link: UdpLink) -> None:
    """A datagram is cut into whole MAVLink 2 frames and each decoded (the fast path); one with a bad CRC
    is counted and the others still taken, as pymavlink's parser does (which takes a cut-short one)."""
    import socket

    tx = MAVLink(None, 7, 1)
    beat = Msg("HEARTBEAT", {"type": 2, "autopilot": 12, "base_mode": 0, "custom_mode": 0,
                             "system_status": 4, "mavlink_version": 3})
    good = [bytes(to_pymavlink(beat).pack(tx)) for _ in range(2)]
    bad = bytearray(good[0])
    bad[-1] ^= 0xFF
    m0 = gcs_link.malformed
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(good[0] + bytes(bad) + good[1], gcs_link.local_address)
        s.sendto(good[0] + good[1][:-3], gcs_link.local_address)  # the second frame cut short
        deadline = time.monotonic() + 20.0
        got: list[Msg] = []
        while time.monotonic() < deadline and len(got) < 3:
            got += gcs_link.receive(0.1)
    assert [m.name for m in got] == ["HEARTBEAT"] * 3 and all(m.src_system == 7 for m in got)
    assert gcs_link.malformed - m0 >= 1
