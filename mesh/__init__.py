"""comap.mesh: the publish/subscribe mesh every participant joins (ground station, companions, the mock).

- :mod:`mesh.bus`: the :class:`~mesh.bus.Bus` protocol and :class:`~mesh.bus.MemoryBus`, the in-process
  medium of the fleet simulator (range, loss, delay, duplication; every fate counted);
- :mod:`mesh.zenoh_bus`: :class:`~mesh.zenoh_bus.ZenohBus`, the real mesh over Eclipse Zenoh (imported on
  its own: it loads the Zenoh runtime).

The key names (``comap/v1/<fleet>/...``) are :mod:`common.keys`: pure, part of the message contract
with :mod:`common.messages`, and used by the agent, which never touches a transport. ``mesh.keys`` is
that same module, so a transport user can take everything from here.
"""

from common import keys
from mesh.bus import Bus, BusStats, MemoryBus, MemoryEndpoint, key_matches

__all__ = ["Bus", "BusStats", "MemoryBus", "MemoryEndpoint", "key_matches", "keys"]
