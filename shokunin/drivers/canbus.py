"""The CAN bus a bending machine's drive and its driver meet on: python-can's interfaces by name
(``virtual``: in this process; ``udp_multicast``: between processes on one host or LAN;
``socketcan``: a Linux CAN interface such as ``can0`` or ``vcan0``), and a channel's text."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from shokunin.runtime.errors import LoadError

INTERFACES = ("virtual", "udp_multicast", "socketcan")
MULTICAST_CHANNEL = "239.74.163.2:43113"  # python-can's IPv4 group and port
NODE_IDS = range(1, 128)  # CANopen node ids
# s: how long a canopen network's reader waits for a frame before it looks up (canopen's default
# is 1 s, and disconnecting waits for it: a bend cell's two networks then took 2 s to close)
NOTIFIER_CYCLE_S = 0.05


@dataclass(frozen=True)
class CanLink:
    """A drive's place on a CAN bus: the interface, its channel and the drive's node id. A
    ``udp_multicast`` channel is ``GROUP`` or ``GROUP:PORT`` (IPv4)."""

    interface: str
    channel: str
    node: int = 5

    def check(self, where: str) -> CanLink:
        """The link itself; LoadError naming ``where`` when a part of it is not one."""
        if self.interface not in INTERFACES:
            raise LoadError.single(where, f"CAN interface {self.interface!r} is not one of {', '.join(INTERFACES)}")
        if self.node not in NODE_IDS:
            raise LoadError.single(where, f"a CANopen node id is 1 to 127, got {self.node}")
        if not self.channel:
            raise LoadError.single(where, "a CAN channel is needed (e.g. can0, or 239.74.163.2:43113)")
        self.options()
        return self

    def options(self) -> dict[str, Any]:
        """python-can's ``can.Bus`` keyword arguments for it."""
        if self.interface == "udp_multicast" and self.channel.count(":") == 1:
            group, port = self.channel.split(":")
            if not port.isdigit() or not 0 < int(port) < 65536:
                raise LoadError.single("--can-channel", f"{self.channel!r}: the port after ':' is 1 to 65535")
            return {"interface": self.interface, "channel": group, "port": int(port)}
        return {"interface": self.interface, "channel": self.channel}
