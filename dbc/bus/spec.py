"""Open a CAN bus from one spec string.

``INTERFACE[:CHANNEL][,key=value...]``, for example::

    socketcan:vcan0            a SocketCAN interface (vcan0 on a Linux host, can0 on a bench)
    udp_multicast              the embedded default bus (python-can udp_multicast, group below)
    udp_multicast:239.74.163.3 another embedded bus in the same namespace
    virtual:test0              python-can's in-process virtual bus (unit tests)

The embedded bus behaves like vcan: every node sees every frame of every other node, in order,
and not its own (``receive_own_messages=False``, as socketcan's default). It only opens inside
a private network namespace that holds nothing but the loopback device (see
:mod:`dbc.bus.netns`), with TTL 0, so no frame can leave the host.
"""

from __future__ import annotations

import errno
import ipaddress
import os
import socket
import time
from dataclasses import dataclass, field
from typing import Any

import can
from can.interfaces.udp_multicast import UdpMulticastBus

DEFAULT_MULTICAST_GROUP = UdpMulticastBus.DEFAULT_GROUP_IPv4
DEFAULT_MULTICAST_PORT = 43113
DEFAULT_BUS_SPEC = "udp_multicast"
RECEIVE_BUFFER_BYTES = 8 << 20


class BusSpecError(ValueError):
    """A bus spec string that cannot be understood or opened."""


class HostNamespaceRefused(BusSpecError):
    """The multicast bus was asked to open where multicast could leave the machine."""


@dataclass(frozen=True)
class BusSpec:
    interface: str
    channel: str | None
    options: dict[str, Any] = field(default_factory=dict)

    def __str__(self) -> str:
        s = self.interface + (f":{self.channel}" if self.channel else "")
        return s + "".join(f",{k}={v}" for k, v in self.options.items())


_INTERFACES = {"socketcan", "udp_multicast", "virtual"}


def _parse_value(text: str) -> Any:
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    return text


def parse_bus_spec(spec: str) -> BusSpec:
    """Parse ``INTERFACE[:CHANNEL][,key=value...]`` (see the module docstring)."""
    if not spec or not spec.strip():
        raise BusSpecError("empty bus spec (try 'udp_multicast' or 'socketcan:vcan0')")
    head, *opts = spec.strip().split(",")
    interface, _, channel = head.partition(":")
    interface = interface.strip()
    if interface not in _INTERFACES:
        raise BusSpecError(
            f"unknown bus interface '{interface}' in '{spec}' "
            f"(known: {', '.join(sorted(_INTERFACES))})"
        )
    options: dict[str, Any] = {}
    for opt in opts:
        key, eq, value = opt.partition("=")
        if not eq or not key.strip():
            raise BusSpecError(f"bad option '{opt}' in bus spec '{spec}' (want key=value)")
        options[key.strip()] = _parse_value(value.strip())
    if interface == "socketcan" and not channel:
        raise BusSpecError("socketcan needs a channel, e.g. 'socketcan:vcan0'")
    if interface == "virtual" and not channel:
        channel = "virtual0"
    if interface == "udp_multicast" and not channel:
        channel = DEFAULT_MULTICAST_GROUP
    if interface == "udp_multicast":
        _check_multicast(spec, channel, options)
    return BusSpec(interface, channel or None, options)


_MULTICAST_OPTIONS = {"port": int, "fd": bool}
"""The options of the embedded bus (its hop limit is always 0, own frames never delivered)."""


def _check_multicast(spec: str, group: str, options: dict[str, Any]) -> None:
    """The embedded bus's channel must be a multicast group, its options known and typed."""
    try:
        addr = ipaddress.ip_address(group)
    except ValueError:
        addr = None
    if addr is None or not addr.is_multicast:
        raise BusSpecError(
            f"udp_multicast needs a multicast group address (224.0.0.0/4 or ff00::/8) as "
            f"its channel, got '{group}' in '{spec}'"
        )
    for key, value in options.items():
        kind = _MULTICAST_OPTIONS.get(key)
        if kind is None:
            raise BusSpecError(
                f"unknown udp_multicast option '{key}' in '{spec}' "
                f"(known: {', '.join(sorted(_MULTICAST_OPTIONS))})"
            )
        if type(value) is not kind:
            raise BusSpecError(
                f"udp_multicast option {key}={value} in '{spec}' must be {kind.__name__}"
            )
    port = options.get("port")
    if port is not None and not 1 <= port <= 65535:
        raise BusSpecError(f"udp_multicast port must be 1 to 65535, got {port} in '{spec}'")


def non_loopback_interfaces() -> list[str]:
    """Network interfaces of the current network namespace other than ``lo``."""
    return [name for _, name in socket.if_nameindex() if name != "lo"]


class IsolatedMulticastBus(UdpMulticastBus):
    """python-can's ``udp_multicast`` bus, confined to the host and behaving like vcan.

    * refuses to open in a network namespace that has any interface besides ``lo``;
    * TTL / hop limit 0: datagrams never leave the host even if a route existed;
    * does not deliver the node's own frames back (multicast loopback delivers them; each
      frame is tagged with a per-bus token in the ``channel`` field and filtered on receipt);
    * a large receive buffer so a slow reader does not lose frames under bursts;
    * a datagram that is not a valid frame is counted (``undecodable``), not raised.
    """

    def __init__(self, channel: str = DEFAULT_MULTICAST_GROUP, **kwargs: Any) -> None:
        others = non_loopback_interfaces()
        if others:
            raise HostNamespaceRefused(
                "the embedded udp_multicast bus only runs inside a private network namespace, "
                f"but this one has the interface(s) {', '.join(others)}: multicast could leave "
                "the machine. Start the embedded bus first: 'canbus run -- COMMAND' for one "
                "command, or 'canbus start' and then 'canbus exec -- COMMAND' in each terminal "
                "(or use 'socketcan:vcan0' on a host with SocketCAN)."
            )
        kwargs.setdefault("port", DEFAULT_MULTICAST_PORT)
        kwargs["hop_limit"] = 0
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"udp_multicast {channel}:{kwargs['port']} (private netns, TTL 0)"
        self._group = channel
        self._token = f"{socket.gethostname()}/{os.getpid()}/{id(self):x}"
        self.undecodable = 0
        sock = getattr(self._multicast, "_socket", None)
        if sock is not None:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)

    def socket_inode(self) -> int | None:
        """Inode of the receiving socket (to look up kernel drop counts in /proc/net/udp)."""
        sock = getattr(self._multicast, "_socket", None)
        return os.fstat(sock.fileno()).st_ino if sock is not None else None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        channel = msg.channel
        msg.channel = self._token
        try:
            super().send(msg, timeout)
        finally:
            msg.channel = channel

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # Own frames (looped back by multicast) and undecodable datagrams are skipped here, not
        # returned as "nothing": a caller draining with recv(timeout=0) must not stop at the
        # first of them while other nodes' frames are still queued behind it.
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(deadline - time.monotonic(), 0.0)
            try:
                msg, filtered = super()._recv_internal(left)
            except can.CanOperationError:
                self.undecodable += 1
                continue
            if msg is None:
                return None, False
            if msg.channel == self._token:
                continue
            msg.channel = self._group
            return msg, filtered


def open_bus(spec: str | BusSpec, **overrides: Any) -> can.BusABC:
    """Open the bus described by ``spec`` (a string or a parsed :class:`BusSpec`)."""
    bs = parse_bus_spec(spec) if isinstance(spec, str) else spec
    options = {**bs.options, **overrides}
    if bs.interface == "udp_multicast":
        try:
            return IsolatedMulticastBus(channel=bs.channel or DEFAULT_MULTICAST_GROUP, **options)
        except BusSpecError:
            raise
        except (OSError, ValueError, TypeError, OverflowError, can.CanError) as exc:
            cause = exc.__cause__ or exc.__context__
            why = f"{exc}" + (f" ({cause})" if cause is not None else "")
            raise BusSpecError(f"cannot open {bs}: {why}") from exc
    if bs.interface == "socketcan":
        options.setdefault("receive_own_messages", False)
        try:
            return can.Bus(interface="socketcan", channel=bs.channel, **options)
        except (OSError, can.CanError) as exc:
            err = getattr(exc, "errno", None) or getattr(exc.__cause__, "errno", None)
            if err == errno.EAFNOSUPPORT or "Address family not supported" in str(exc):
                raise BusSpecError(
                    f"cannot open {bs}: this kernel has no SocketCAN (AF_CAN, errno 97). Use the "
                    "embedded bus ('udp_multicast' inside 'canbus run') or run inside a "
                    "user-mode Linux kernel with vcan (tools/uml/uml-run)."
                ) from exc
            raise BusSpecError(f"cannot open {bs}: {exc}") from exc
    options.setdefault("receive_own_messages", False)
    try:
        return can.Bus(interface="virtual", channel=bs.channel, **options)
    except (ValueError, TypeError, can.CanError) as exc:
        raise BusSpecError(f"cannot open {bs}: {exc}") from exc


def socketcan_available() -> tuple[bool, str]:
    """Whether this kernel offers AF_CAN raw sockets, with the reason when it does not."""
    af_can = getattr(socket, "AF_CAN", None)
    if af_can is None:
        return False, "this Python has no socket.AF_CAN"
    try:
        s = socket.socket(af_can, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return False, f"AF_CAN sockets fail here ({exc.strerror}, errno {exc.errno})"
    s.close()
    return True, ""
