"""Bus access: python-can's standard CLI options plus ``--bus`` and a SocketCAN default.

Like every python-can tool: ``-i/--interface``, ``-c/--channel`` (alias ``--bus``),
``-b/--bitrate``, ``--bus-kwargs k=v ...``, and, when no interface is given, the
``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_BITRATE`` environment and python-can's
config files. If none of those names an interface, SocketCAN is used (docs/model.md §7).
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import can
import can.cli

from ..config import ConfigError

DEFAULT_INTERFACE = "socketcan"
DEFAULT_CHANNEL = "vcan0"
#: IPv4 TTL / IPv6 hop limit of udp_multicast frames unless ``--bus-kwargs hop_limit=N`` says
#: otherwise: 0 keeps them on this host (the kernel delivers the looped-back copy to every
#: local member and sends nothing on the network), where python-can's default, 1, also puts
#: every frame on the LAN: the frames of a drive would leave the host, and each send paid
#: for the network device as well (about 10 us per frame on this VM, benchmarks/bench_rt.py)
UDP_HOP_LIMIT = 0


def data_frame(fid: int, data: bytes, timestamp: float, fd: bool, channel: str) -> can.Message:
    """The ``can.Message`` of a frame a node sends: standard ID ``fid``, CAN FD with bitrate
    switch when ``fd`` (what the guard's datagram template, the record and the interfaces'
    ``send`` all build it as)."""
    return can.Message(arbitration_id=fid, data=data, is_extended_id=False, is_fd=fd, bitrate_switch=fd,
                       timestamp=timestamp, channel=channel, is_rx=False)


class BusWrapper(can.BusABC):
    """A python-can bus that wraps another, ``self.bus`` (set by the subclass before
    ``BusABC.__init__``): its state, file descriptor, transmit-buffer flush and shutdown pass
    through. Subclasses implement ``send`` and ``_recv_internal``; work that must happen before
    the wrapped bus shuts down goes in :meth:`_before_shutdown`."""

    bus: can.BusABC

    @property
    def state(self) -> can.BusState:
        return self.bus.state

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        self.bus.state = new_state

    def fileno(self) -> int:
        return self.bus.fileno()

    def flush_tx_buffer(self) -> None:
        self.bus.flush_tx_buffer()

    def _before_shutdown(self) -> None:
        """Called once, before the wrapped bus shuts down (default: nothing)."""

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        try:
            self._before_shutdown()
        finally:
            super().shutdown()
            self.bus.shutdown()


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """python-can's bus options (can.cli) and ``--bus CHANNEL`` as the project's alias."""
    can.cli.add_bus_arguments(parser, group_title="bus arguments (python-can)")
    parser.add_argument("--bus", dest="channel", default=argparse.SUPPRESS, metavar="CHANNEL",
                        help="CAN channel, e.g. vcan0 or can0 (same as --channel)")


def bus_config(ns: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments for ``can.Bus`` from parsed options, env and config files."""
    config: dict[str, Any] = {}
    for key in ("channel", "interface", "bitrate", "fd", "data_bitrate", "timing"):
        if key in ns and getattr(ns, key) is not None:
            config[key] = getattr(ns, key)
    if "bus_kwargs" in ns and ns.bus_kwargs:
        config.update(ns.bus_kwargs)
    if "interface" not in config:
        try:  # env and python-can config files, as can.Bus() would read them
            loaded = can.util.load_config(config={k: v for k, v in config.items() if k == "channel"})
            config.setdefault("interface", loaded["interface"])
            if "channel" in loaded and loaded["channel"] is not None:
                config.setdefault("channel", loaded["channel"])
        except Exception:  # noqa: BLE001 - no interface configured anywhere
            config["interface"] = DEFAULT_INTERFACE
    config.setdefault("channel", os.environ.get("CAN_CHANNEL", DEFAULT_CHANNEL))
    if config["interface"] == "udp_multicast":
        config.setdefault("fd", False)  # classic CAN frames
        config.setdefault("hop_limit", UDP_HOP_LIMIT)
    return config


def describe(config: dict[str, Any]) -> str:
    extra = {k: v for k, v in config.items() if k not in ("interface", "channel")}
    tail = " " + " ".join(f"{k}={v}" for k, v in extra.items()) if extra else ""
    return f"{config['interface']}:{config['channel']}{tail}"


def open_bus(config: dict[str, Any], accept_ids: Any = None) -> can.BusABC:
    """Open the bus; failure is a one-line ConfigError naming the interface and channel.

    ``accept_ids`` (11-bit IDs): kernel filters from the start on SocketCAN (``can_filters``
    applied right after the socket is bound), so a flood of other IDs never queues up."""
    extra: dict[str, Any] = {}
    if accept_ids is not None and config.get("interface") == "socketcan":
        extra["can_filters"] = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(accept_ids)]
    try:
        return can.Bus(**config, **extra)
    except Exception as exc:  # noqa: BLE001 - report any backend failure in one line
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError(f"bus {describe(config)}: cannot open ({msg})") from None


def vcan_available(channel: str = DEFAULT_CHANNEL) -> bool:
    """True when a SocketCAN interface ``channel`` exists and opens on this host."""
    if not os.path.exists(f"/sys/class/net/{channel}"):
        return False
    try:
        bus = can.Bus(interface="socketcan", channel=channel)
    except Exception:  # noqa: BLE001
        return False
    bus.shutdown()
    return True
