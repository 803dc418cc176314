"""The live view: a track served to Foxglove over its WebSocket protocol while it is written (``--live``).

The official ``foxglove-sdk`` server (optional extra ``live``: ``pip install 'uwbcli[live]'``) on
``HOST:PORT`` (default 127.0.0.1:8765, loopback unless told otherwise) carries the same topics as a track MCAP
(:class:`uwbcli.io.foxglove.TrackScene`: ``/uwb/track`` with each row and its status, ``/uwb/pose/<tag>``,
``/uwb/path/<tag>``, ``/uwb/uncertainty/<tag>``, ``/uwb/anchors``) plus the ranges of each epoch on
``/uwb/ranges``. The anchors are sent again every second, so a client that connects late still sees them;
path segments sent before a client connected are not sent again. Open it in Foxglove with "Open connection",
``ws://127.0.0.1:8765``.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Protocol

from uwbcli.errors import UwbError
from uwbcli.io.foxglove import TrackScene
from uwbcli.io.schemas import RANGES_SCHEMA_NAME, SCHEMAS, TOPIC_RANGES
from uwbcli.io.track_mcap import track_message
from uwbcli.model import Epoch, Site

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
ANCHORS_EVERY_S = 1.0


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` to (host, port); ValueError with the reason otherwise (port 0: any free port). An IPv6
    host is written ``[::1]:8765``; unbracketed, ``::1:8765`` is host ``::1`` port 8765 when ``::1`` is an
    address, and a bare address (``::1``, ``fe80::1``, ``[::1]``) is that host on the default port."""
    if not text.startswith("[") and text.count(":") > 1:
        text = _bare_ipv6(text)
    elif text.startswith("[") and text.endswith("]"):
        text = f"{text}:{DEFAULT_PORT}"  # a bracketed host alone: the default port
    host, sep, port_text = text.rpartition(":")
    host = host.strip("[]") if sep else DEFAULT_HOST
    if not host:
        host = DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"{text!r} is not [HOST:]PORT (e.g. 8765, 127.0.0.1:8765 or [::1]:8765)") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"port {port} is not in 0..65535")
    return host, port


def _bare_ipv6(text: str) -> str:
    """An unbracketed IPv6 ``HOST:PORT`` or bare ``HOST`` as ``[HOST]:PORT``; ValueError when neither reads."""
    import ipaddress

    def address(value: str) -> bool:
        try:
            ipaddress.IPv6Address(value)
        except ValueError:
            return False
        return True

    host, _, port = text.rpartition(":")
    if address(host) and port.isdigit():
        return f"[{host}]:{port}"
    if address(text):
        return f"[{text}]:{DEFAULT_PORT}"
    raise ValueError(f"{text!r} is not [HOST:]PORT: write an IPv6 host in brackets, e.g. [::1]:{DEFAULT_PORT}")


def host_port(host: str, port: int) -> str:
    """``host:port`` as a URL writes it: an IPv6 address in brackets (``[::1]:8765``, not ``::1:8765``)."""
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


class TrackSink(Protocol):
    def write(self, row: dict[str, Any]) -> None: ...

    def finish(self) -> None: ...


class LiveView:
    """A Foxglove WebSocket server fed row by row (:meth:`write`) and epoch by epoch (:meth:`epoch`, from any
    thread); :meth:`close` stops it. A UwbError when the extra is missing or the port cannot be bound."""

    def __init__(self, address: str, site: Site, columns: list[str], tag_height: float | None = None) -> None:
        host, port = parse_address(address)
        try:
            import foxglove
        except ImportError:
            raise UwbError("--live needs the 'live' extra: pip install 'uwbcli[live]'") from None
        self._foxglove = foxglove
        foxglove.set_log_level("ERROR")  # the SDK's own info lines would mix with uwb's on stderr
        try:
            self.server = foxglove.start_server(name="uwb", host=host, port=port)
        except Exception as err:  # the SDK raises its own error types (address in use, bad host)
            raise UwbError(f"--live {address}: cannot serve on {host_port(host, port)}: {err}") from None
        self.host, self.port = host, int(self.server.port)
        self.columns = list(columns)
        self._lock = threading.Lock()
        self._channels: dict[str, Any] = {}
        self._last_log_time = 0
        self._anchors_at = time.monotonic()
        z = float(tag_height if tag_height is not None else site.tag_height or 0.0)
        self.scene = TrackScene(site.anchors, z, self._publish)

    @property
    def url(self) -> str:
        return f"ws://{host_port(self.host, self.port)}"

    def _publish(self, topic: str, schema: str, message: dict[str, Any], log_time: int) -> None:
        with self._lock:
            channel = self._channels.get(topic)
            if channel is None:
                channel = self._channels[topic] = self._foxglove.Channel(topic, schema=SCHEMAS[schema])
        channel.log(message, log_time=log_time)

    def _log_time(self, t: float) -> int:
        ns = max(0, int(round(t * 1e9)), self._last_log_time)
        self._last_log_time = ns
        return ns

    def epoch(self, e: Epoch) -> None:
        """An epoch's ranges on ``/uwb/ranges`` (called by the reader, before its row)."""
        message: dict[str, Any] = {"t": e.t, "tag": e.tag, "ranges": dict(e.ranges)}
        if e.point:
            message["point"] = e.point
        self._publish(TOPIC_RANGES, RANGES_SCHEMA_NAME, message, max(0, int(round(e.t * 1e9))))

    def write(self, row: dict[str, Any]) -> None:
        t = float(row["t"])
        log_time = self._log_time(t)
        self.scene.row(track_message(row, self.columns), t, log_time)
        now = time.monotonic()
        if now - self._anchors_at >= ANCHORS_EVERY_S:
            self._anchors_at = now
            self.scene.write_anchors(t, log_time)

    def close(self) -> None:
        self.scene.finish()
        self.server.stop()
        for channel in self._channels.values():
            channel.close()


class Tee:
    """A track writer that also feeds the live view."""

    def __init__(self, writer: TrackSink, live: LiveView) -> None:
        self.writer, self.live = writer, live

    def write(self, row: dict[str, Any]) -> None:
        self.writer.write(row)
        self.live.write(row)

    def write_block(self, block: dict[str, Any]) -> None:
        """The block to the writer at once (:func:`~uwbcli.io.track.write_track_block`), its rows to the view."""
        from uwbcli.io.track import block_rows, write_track_block

        write_track_block(self.writer, block)
        for row in block_rows(block):
            self.live.write(row)

    def finish(self) -> None:
        self.writer.finish()
