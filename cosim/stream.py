"""A live stream of a run: one JSON object per communication point, sent by UDP, as PlotJuggler reads it.

PlotJuggler's "UDP Server" with the "JSON" protocol parses each datagram as one JSON object, flattens it into
series named by their keys and, with "use field as timestamp if available" ticked and the field named
``timestamp``, plots them against that field (docs/live-stream.md). So each message is a flat object::

    {"timestamp": 12.35, "plant.eta.z": 1.0132..., "controller.d_hat.z": -0.0211..., ...}

``timestamp`` is the simulated time; every value is printed as the CSV prints it (``%.17g``, the same digits),
a value that is not finite as ``null`` (JSON has no NaN, and PlotJuggler stops its server on a message it
cannot parse). The first message is the initial point, then one per step: one per row of the CSV.

Sending never holds up the loop: the socket is non-blocking and connected once (the host is resolved before
the run), and a send that fails is counted by its error, not retried. Nobody listening on this host shows as
ECONNREFUSED on the send after the one the kernel bounced; elsewhere UDP cannot tell.
"""

from __future__ import annotations

import errno
import fnmatch
import math
import socket
import warnings
from urllib.parse import urlsplit

from .errors import CosimError, CosimWarning
from .results import FLOAT_FORMAT

# the tracking signals, the references, the forces and the estimated disturbances, of whichever component
DEFAULT_SIGNALS = ("*.eta.*", "*.eta_d.*", "*.tau.*", "*.d_hat.*")
# PlotJuggler's UDP server reads a datagram into 2048 bytes (udp_server.cpp); a longer one is cut short
PLOTJUGGLER_DATAGRAM = 2048


def parse_udp_url(url: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` as (host, port), else a ValueError naming it."""
    parts = urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "udp" or not parts.hostname or port is None or not 0 < port < 65536 or parts.path.strip("/"):
        raise ValueError(f"--stream {url!r}: give udp://HOST:PORT, e.g. udp://127.0.0.1:9870 (PlotJuggler's default "
                         "port)")
    return parts.hostname, port


def choose_signals(columns: list[str], signals: list[str] | None = None) -> list[str]:
    """The columns ``signals`` names (full names or patterns such as ``controller.d_hat.*``), in the log's
    order; default :data:`DEFAULT_SIGNALS`. A name that matches no column is a CosimError naming it."""
    patterns = list(signals) if signals else list(DEFAULT_SIGNALS)
    unmatched = [p for p in patterns if not fnmatch.filter(columns, p)]
    if signals and unmatched:
        raise CosimError(f"--signals {', '.join(unmatched)}: no such output; the outputs are {', '.join(columns)}")
    return [c for c in columns if any(fnmatch.fnmatchcase(c, p) for p in patterns)]


class UdpStream:
    """Sends ``signals`` (see :func:`choose_signals`) of each logged row to ``url`` (``udp://HOST:PORT``)."""

    def __init__(self, url: str, signals: list[str] | None = None):
        host, port = parse_udp_url(url)
        try:
            family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        except socket.gaierror as err:
            raise ValueError(f"--stream {url!r}: cannot resolve {host!r} ({err.strerror})") from None
        self.url, self.patterns = url, signals
        self.socket = socket.socket(family, kind, proto)
        self.socket.setblocking(False)
        self.socket.connect(address)
        self.signals: list[str] = []
        self.index: list[int] = []
        self.sent = 0
        self.failed: dict[str, int] = {}
        self.largest = 0

    def bind(self, columns: list[str]) -> None:
        """Choose the signals among the log's ``columns`` (before the first row is sent)."""
        self.signals = choose_signals(columns, self.patterns)
        self.index = [columns.index(c) for c in self.signals]
        self._keys = [f'"{c}":' for c in self.signals]
        self._template = "{" + ",".join(f"{k}{FLOAT_FORMAT}" for k in ['"timestamp":', *self._keys]) + "}"
        worst = len('{"timestamp":}') + 24 + sum(len(k) + 25 for k in self._keys)  # %.17g: at most 24 characters
        if worst > PLOTJUGGLER_DATAGRAM:
            warnings.warn(f"--stream: {len(self.signals)} signals make messages of up to {worst} bytes; PlotJuggler's "
                          f"UDP server reads {PLOTJUGGLER_DATAGRAM}: choose fewer with --signals", CosimWarning,
                          stacklevel=2)

    def message(self, t: float, row: list[float]) -> bytes:
        """The JSON object of one row: the simulated time ``t`` and the chosen signals."""
        values = [t, *(row[i] for i in self.index)]
        if math.isfinite(sum(values)):  # all finite (a NaN or an infinity would carry into the sum): one format
            return (self._template % tuple(values)).encode()
        return ("{" + ",".join(k + _number(v) for k, v in zip(['"timestamp":', *self._keys], values)) + "}").encode()

    def send(self, t: float, row: list[float]) -> None:
        """Send one row without waiting; a failed send is counted by its error."""
        payload = self.message(t, row)
        self.largest = max(self.largest, len(payload))
        try:
            self.socket.send(payload)
            self.sent += 1
        except OSError as err:  # BlockingIOError (a full buffer), ConnectionRefusedError (nobody listens) ...
            name = errno.errorcode.get(err.errno, str(err.errno))
            self.failed[name] = self.failed.get(name, 0) + 1

    def close(self) -> None:
        self.socket.close()

    def summary(self) -> dict:
        """``summary.json``'s ``stream`` entry: where to, which signals, messages sent and failed (by error)."""
        return {"url": self.url, "signals": self.signals, "sent": self.sent, "failed": sum(self.failed.values()),
                "errors": dict(self.failed), "largest_bytes": self.largest}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _number(value: float) -> str:
    return FLOAT_FORMAT % value if math.isfinite(value) else "null"
