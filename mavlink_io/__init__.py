"""mavlink_io: the thin pymavlink transport (UDP, TCP, serial) under the pure MAVLink protocol state machines.

- :mod:`mavlink_io.codec`: pymavlink's MAVLink 2 codec and :class:`~common.mavproto.Msg` conversion;
- :mod:`mavlink_io.link`: link strings (:func:`parse_link`), :class:`Link` (alias ``UdpLink``),
  signing, ``.tlog``;
- :mod:`mavlink_io.transport`: the byte transports (UDP in/out, TCP client/server, serial);
- :mod:`mavlink_io.clock`: :class:`WallClock`, :class:`ScaledClock`;
- :mod:`mavlink_io.client`: :class:`MavlinkClient`, blocking helpers over the protocol machines.
"""

from mavlink_io.client import LinkTimeout, MavlinkClient
from mavlink_io.clock import Clock, ScaledClock, WallClock
from mavlink_io.link import (
    GCS_SYSTEM_ID,
    MAV_COMP_ID_MISSIONPLANNER,
    Link,
    LinkSpec,
    LinkSpecError,
    UdpLink,
    parse_link,
)

__all__ = [
    "GCS_SYSTEM_ID", "MAV_COMP_ID_MISSIONPLANNER", "Clock", "Link", "LinkSpec", "LinkSpecError",
    "LinkTimeout", "MavlinkClient", "ScaledClock", "UdpLink", "WallClock", "parse_link",
]
