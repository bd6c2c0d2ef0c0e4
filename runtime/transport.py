"""TCP transport of obstacle estimates on the loopback interface, with dropout semantics.

:class:`EstimateServer` is the perception side (``vlink perceive``): it accepts controller
process, greets it (:class:`~vlink.runtime.protocol.HelloMsg`), hands the latest
:class:`~vlink.runtime.protocol.SceneMsg` it sent to the perception loop, and publishes
:class:`~vlink.runtime.protocol.EstimateMsg` to it. It serves one controller: a second one,
while the first is connected, is greeted ``busy`` and closed (two controllers had shared one
scene slot, and each took the other's ball for its own obstacle in half the frames).
:class:`EstimateClient` is the controller side: a background thread connects (and
reconnects), reads frames and keeps the recent valid estimates, so that the estimate of
frame k is found when it is asked for even where that of frame k + 1 came first (a server
faster than the latency had made every frame a dropout).

Dropout semantics (the client never raises on what the peer sends):

- a malformed payload (bad JSON, wrong types, NaN, unknown version) is counted and dropped;
  ``max_bad_in_row`` of them in a row, a length prefix over the limit, or a partial frame
  that stalls for ``stall_s`` mean the stream is out of sync: the client drops the
  connection and reconnects;
- an estimate older than the one held (``frame_stamp_s`` going back), or of another
  episode than :meth:`EstimateClient.start_episode` set, is *late*: dropped;
- an estimate of a frame later than any scene sent in the episode is malformed (it would
  have held the newest place, and every real estimate after it been taken for late);
- a dead peer (connection refused or reset, EOF) is retried every ``reconnect_s``;
- a missing estimate is simply absent: :meth:`EstimateClient.wait_for` returns ``None`` at
  its timeout and the consumer treats that frame as dropped (staleness is the consumer's
  business, :mod:`vlink.runtime.tracking`).

Only loopback hosts are accepted: estimates are unauthenticated.
"""

from __future__ import annotations

import collections
import contextlib
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from vlink.errors import InputError, VlinkError
from vlink.runtime.protocol import (
    EstimateMsg,
    FrameReader,
    HelloMsg,
    ProtocolError,
    SceneMsg,
    decode,
    encode,
)

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")
#: estimates a client keeps for :meth:`EstimateClient.wait_for` (a second at 30 Hz)
RECENT = 32


class TransportError(VlinkError, OSError):
    """The estimate server cannot listen (port in use, no permission); names the address."""


def check_loopback(host: str) -> str:
    """Return ``host`` if it is a loopback address, else raise ValueError."""
    if host not in LOOPBACK_HOSTS:
        raise InputError(f"host {host!r} is not loopback; estimates are served on 127.0.0.1 only")
    return host


@dataclass
class LinkStats:
    """Counters of one end of the link (read them in tests and summaries)."""

    received: int = 0
    malformed: int = 0
    late: int = 0
    connects: int = 0
    disconnects: int = 0
    sent: int = 0
    send_failures: int = 0
    refused: int = 0  #: connections greeted busy (a second controller) and closed


class _Peer:
    """One accepted connection on the server: its socket, reader thread and latest scene."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.alive = True
        self.lock = threading.Lock()


class EstimateServer:
    """Serve estimates on ``host:port`` (port 0 picks a free one; see :attr:`port`).

    Args:
        host: loopback address to bind.
        port: TCP port, 0 for any free port.
        send_timeout_s: a client that cannot take a frame within this time is dropped.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, send_timeout_s: float = 0.2):
        check_loopback(host)
        fam = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(fam, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._sock.bind((host, port))
        except OSError as e:
            self._sock.close()
            raise TransportError(f"cannot listen on {host}:{port}: {e.strerror}") from None
        self._sock.listen(4)
        self._sock.settimeout(0.05)
        self.host, self.port = host, self._sock.getsockname()[1]
        self.send_timeout_s = send_timeout_s
        self.stats = LinkStats()
        self._peers: list[_Peer] = []
        self._lock = threading.Lock()
        self._scene_cv = threading.Condition()
        self._scene: SceneMsg | None = None
        self._stop = threading.Event()
        self._accept_thread = threading.Thread(target=self._accept_loop, daemon=True)
        self._accept_thread.start()

    @property
    def n_clients(self) -> int:
        with self._lock:
            return sum(p.alive for p in self._peers)

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.settimeout(0.05)
            with self._lock:
                busy = any(p.alive for p in self._peers)
            if busy:
                with contextlib.suppress(OSError):
                    conn.settimeout(self.send_timeout_s)
                    conn.sendall(encode(HelloMsg(busy=True)))
                with contextlib.suppress(OSError):
                    conn.close()
                self.stats.refused += 1
                continue
            peer = _Peer(conn)
            with self._lock:
                self._peers.append(peer)
                self.stats.connects += 1
            self._send(peer, encode(HelloMsg()), count=False)
            threading.Thread(target=self._read_loop, args=(peer,), daemon=True).start()

    def _read_loop(self, peer: _Peer) -> None:
        reader = FrameReader()
        while not self._stop.is_set() and peer.alive:
            try:
                data = peer.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                break
            if not data:
                break
            try:
                payloads = reader.feed(data)
            except ProtocolError:
                self.stats.malformed += 1
                break
            for p in payloads:
                try:
                    msg = decode(p)
                except Exception:  # ProtocolError, or anything else a peer's bytes cause:
                    # the reader must not die with the peer still counted as connected
                    self.stats.malformed += 1
                    continue
                if isinstance(msg, SceneMsg):
                    self.stats.received += 1
                    with self._scene_cv:
                        self._scene = msg
                        self._scene_cv.notify_all()
        self._drop(peer)

    def _drop(self, peer: _Peer) -> None:
        if peer.alive:
            peer.alive = False
            self.stats.disconnects += 1
        with contextlib.suppress(OSError):
            peer.sock.close()
        with self._lock:
            self._peers = [p for p in self._peers if p.alive]

    def next_scene(self, timeout_s: float) -> SceneMsg | None:
        """The newest scene received since the last call, waiting up to ``timeout_s``."""
        with self._scene_cv:
            if self._scene is None:
                self._scene_cv.wait(timeout_s)
            msg, self._scene = self._scene, None
            return msg

    def publish(self, msg: EstimateMsg) -> int:
        """Send ``msg`` to every connected client; return how many took it."""
        frame = encode(msg)
        return self.send_raw(frame)

    def send_raw(self, data: bytes) -> int:
        """Send bytes as they are to every client (fault injection uses it for garbage)."""
        with self._lock:
            peers = list(self._peers)
        return sum(self._send(peer, data) for peer in peers)

    def _send(self, peer: _Peer, data: bytes, count: bool = True) -> bool:
        try:
            with peer.lock:
                peer.sock.settimeout(self.send_timeout_s)
                peer.sock.sendall(data)
                peer.sock.settimeout(0.05)
        except OSError:
            self.stats.send_failures += 1
            self._drop(peer)
            return False
        self.stats.sent += count
        return True

    def close(self) -> None:
        """Stop accepting, close every connection (idempotent)."""
        self._stop.set()
        with contextlib.suppress(OSError):
            self._sock.close()
        with self._lock:
            peers = list(self._peers)
        for p in peers:
            self._drop(p)
        self._accept_thread.join(timeout=1.0)

    def __enter__(self) -> EstimateServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class EstimateClient:
    """Controller-side reader of an :class:`EstimateServer` (see the module's dropout rules).

    Args:
        host, port: the server (loopback only).
        reconnect_s: wait between connection attempts to a dead peer [s].
        stall_s: a partial frame older than this drops the connection [s].
        max_bad_in_row: this many malformed payloads in a row drop the connection.
        clock: the seconds a stall is measured in (``time.monotonic``; a test passes its
            own, so that a stall is judged on the time it sets, not on how busy the
            machine is).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 5555,
        *,
        reconnect_s: float = 0.1,
        stall_s: float = 1.0,
        max_bad_in_row: int = 3,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        check_loopback(host)
        if not 0 < port < 65536:
            raise InputError(f"port must be in 1..65535, got {port}")
        self.host, self.port = host, port
        self.reconnect_s, self.stall_s, self.max_bad_in_row = reconnect_s, stall_s, max_bad_in_row
        self._clock = clock
        self.stats = LinkStats()
        self._cv = threading.Condition()
        self._latest: EstimateMsg | None = None
        #: the episode's recent estimates, oldest first (the one asked for may not be newest)
        self._recent: collections.deque[EstimateMsg] = collections.deque(maxlen=RECENT)
        self._newest_scene_s: float | None = None  # stamp of the episode's newest scene sent
        self._episode = 0
        #: the server's greeting on the current connection (None: none yet)
        self.hello: HelloMsg | None = None
        #: why the last payload was refused (a server of another protocol version, say)
        self.last_error: str | None = None
        self._sock: socket.socket | None = None
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def start_episode(self, episode: int | None = None) -> int:
        """Forget the held estimate; from now on accept only estimates of ``episode``.

        None takes the next number after the current one. Returns the episode number.
        """
        with self._cv:
            self._episode = self._episode + 1 if episode is None else int(episode)
            self._latest, self._newest_scene_s = None, None
            self._recent.clear()
            return self._episode

    def latest(self) -> EstimateMsg | None:
        """The newest valid estimate received so far (None before the first)."""
        with self._cv:
            return self._latest

    def wait_for(self, frame_stamp_s: float, timeout_s: float) -> EstimateMsg | None:
        """Wait up to ``timeout_s`` for an estimate of a frame taken at or after ``frame_stamp_s``:
        that frame's own where it came (also after a later frame's), else the newest.

        Returns it, or None when none came in time (a dropped frame), and None at once when
        the connection drops during the wait: the scene went with it, so its estimate
        cannot come (a dead peer had held the caller, the controller's loop, for the whole
        timeout).
        """
        deadline = time.monotonic() + timeout_s
        with self._cv:
            drops = self.stats.disconnects
            while True:
                for m in self._recent:
                    if abs(m.frame_stamp_s - frame_stamp_s) <= 1e-9:
                        return m
                m = self._latest
                if m is not None and m.frame_stamp_s >= frame_stamp_s - 1e-9:
                    return m
                left = deadline - time.monotonic()
                if left <= 0 or self.stats.disconnects != drops:
                    return None
                self._cv.wait(left)

    def wait_greeted(self, timeout_s: float) -> HelloMsg | None:
        """Block until the server's greeting came or ``timeout_s`` passed; return it (None:
        no greeting, from a listener that is not ``vlink perceive``, or none at all)."""
        deadline = time.monotonic() + timeout_s
        while self.hello is None and time.monotonic() < deadline:
            time.sleep(0.01)
        return self.hello

    def wait_connected(self, timeout_s: float) -> bool:
        """Block until connected or ``timeout_s`` passed; return whether connected."""
        deadline = time.monotonic() + timeout_s
        while not self.connected and time.monotonic() < deadline:
            time.sleep(0.01)
        return self.connected

    def send_scene(self, msg: SceneMsg) -> bool:
        """Send a scene to the server; False (and nothing raised) when not connected."""
        sock = self._sock
        if sock is None:
            return False
        # the scene counts as sent before its bytes leave: a fast server's estimate of it
        # can reach the reader thread before sendall returns (it was then refused as an
        # estimate of a frame never sent, and the frame lost)
        with self._cv:
            before = self._newest_scene_s
            if msg.episode == self._episode:
                self._newest_scene_s = msg.stamp_s if before is None else max(before, msg.stamp_s)
            recorded = self._newest_scene_s
        try:
            with self._send_lock:
                sock.sendall(encode(msg))
        except OSError:
            self.stats.send_failures += 1
            with self._cv:
                if self._newest_scene_s == recorded:  # no other scene or episode since
                    self._newest_scene_s = before
            return False
        self.stats.sent += 1
        return True

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                sock = socket.create_connection((self.host, self.port), timeout=0.5)
            except OSError:
                self._stop.wait(self.reconnect_s)
                continue
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(0.05)
            self._sock = sock
            self.stats.connects += 1
            try:
                self._read(sock)
            finally:
                self._sock = None
                if self.hello is not None and not self.hello.busy:  # "busy" stays to be read
                    self.hello = None
                with self._cv:  # wakes a wait_for: its estimate cannot come any more
                    self.stats.disconnects += 1
                    self._cv.notify_all()
                with contextlib.suppress(OSError):
                    sock.close()
            self._stop.wait(self.reconnect_s)

    def _read(self, sock: socket.socket) -> None:
        reader = FrameReader()
        bad_in_row = 0
        partial_since: float | None = None
        while not self._stop.is_set():
            try:
                data = sock.recv(65536)
            except TimeoutError:
                data = None
            except OSError:
                return
            if data == b"":
                return
            if data:
                try:
                    payloads = reader.feed(data)
                except ProtocolError:
                    self.stats.malformed += 1
                    return
                for p in payloads:
                    if self._accept(p):
                        bad_in_row = 0
                    else:
                        bad_in_row += 1
                        if bad_in_row >= self.max_bad_in_row:
                            return
                if payloads:  # a message ended: the stream is flowing, whatever is pending
                    partial_since = None
            now = self._clock()
            if reader.pending:
                partial_since = now if partial_since is None else partial_since
                if now - partial_since > self.stall_s:
                    self.stats.malformed += 1
                    return
            else:
                partial_since = None

    def _accept(self, payload: bytes) -> bool:
        try:
            msg = decode(payload)
        except Exception as e:  # ProtocolError, or anything else the bytes cause: the reader
            # thread must not end (it would never deliver an estimate again)
            self.stats.malformed += 1
            self.last_error = str(e)
            return False
        if isinstance(msg, HelloMsg):
            self.hello = msg
            return True
        if not isinstance(msg, EstimateMsg):
            self.stats.malformed += 1
            return False
        with self._cv:
            if msg.episode != self._episode:
                self.stats.late += 1
                return True
            newest = self._newest_scene_s
            if newest is not None and msg.frame_stamp_s > newest + 1e-9:
                self.stats.malformed += 1  # a frame that was never sent: from the future
                self.last_error = f"an estimate of frame {msg.frame_stamp_s}, never sent"
                return False
            if self._latest is not None and msg.frame_stamp_s < self._latest.frame_stamp_s:
                self.stats.late += 1
                return True
            self._latest = msg
            self._recent.append(msg)
            self.stats.received += 1
            self._cv.notify_all()
        return True

    def close(self) -> None:
        """Stop the reader thread and close the connection (idempotent)."""
        self._stop.set()
        sock = self._sock
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
        self._thread.join(timeout=1.0)

    def __enter__(self) -> EstimateClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
