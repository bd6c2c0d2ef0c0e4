"""The session's web page and websocket, on aiohttp, served on 127.0.0.1 only.

Routes: ``GET /`` the page, ``GET /static/{file}`` its script and style (vendored in
``vlink/teleop/static``: nothing comes from a CDN), ``GET /ws`` the websocket.

The first tab to open the websocket controls (its keys and gamepad feed the
:class:`~vlink.teleop.devices.browser.BrowserInput`, its buttons start, stop and reset);
while it is open, later tabs watch (``server.extra_tabs: watch``: screens and state, no
input) or are turned away (``refuse``: a ``{"type": "refused"}`` message, then the
socket closes). When the controlling tab closes, the device is detached (the loop stops
the arm) and the next tab to open takes control.

Server to page: binary messages, one screen each: a 16-byte header ``<B3xId`` (screen id
of :data:`vlink.teleop.vision.SCREENS`, the input sequence number the frame's state had
seen, the frame's trial time [s]) then the JPEG; each tab gets only the newest frame of
each screen (a slow tab skips frames, never queues them). JSON text messages: ``role``
once, ``state`` (:meth:`~vlink.teleop.session.Session.state`, with the gamepad's rumble)
at ``screens.rate_hz``. Page to server: ``keys``, ``gamepad``
(:mod:`vlink.teleop.devices.browser`), ``cmd`` (``start``/``stop``/``reset``), ``orbit``
(yaw, pitch [rad], dist [m]), ``experimenter`` (show the view or not).
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import json
import math
import socket
import struct
import threading
from importlib import resources
from typing import Any

from aiohttp import WSMsgType, web

from vlink.errors import VlinkError
from vlink.teleop.session import Session

HOST = "127.0.0.1"
HEADER = struct.Struct("<B3xId")


class PortTaken(VlinkError):
    """The session's port is in use on 127.0.0.1."""


def reserve_port(port: int) -> socket.socket:
    """A listening socket on ``127.0.0.1:port`` (0: a free port), or :class:`PortTaken`:
    bound before the session starts its workers, so a taken port costs nothing."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.bind((HOST, port))
    except OSError as e:
        sock.close()
        if e.errno == errno.EADDRINUSE:
            raise PortTaken(
                f"port {port} on {HOST} is already taken (another vlink teleop?): "
                "give server.port=PORT, or server.port=0 for any free one"
            ) from None
        raise
    sock.listen(16)
    return sock


def static_dir() -> Any:
    return resources.files("vlink.teleop") / "static"


class _Tab:
    """One open page: its socket, role, the newest frame of each screen not yet sent, and
    whether it shows the experimenter's view."""

    def __init__(self, ws: web.WebSocketResponse, role: str, show_experimenter: bool) -> None:
        self.ws, self.role = ws, role
        self.frames: dict[int, bytes] = {}
        self.wake = asyncio.Event()
        self.show_experimenter = show_experimenter


class TeleopServer:
    """The page and websocket of one :class:`Session` (module docstring).

    ``start()`` binds ``127.0.0.1:port`` (0: a free port; :attr:`port` says which) and
    serves from its own thread; a port in use is a :class:`PortTaken` line.
    """

    def __init__(self, session: Session, port: int) -> None:
        self.session, self.want_port = session, port
        self.port = port
        self.tabs: list[_Tab] = []
        self.controller: _Tab | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._serve, name="vlink-teleop-web", daemon=True)

    # -- lifecycle ------------------------------------------------------------------------
    def start(self, sock: socket.socket | None = None) -> TeleopServer:
        """Serve on ``sock`` (from :func:`reserve_port`) or on a port bound here."""
        sock = sock if sock is not None else reserve_port(self.want_port)
        self.port = sock.getsockname()[1]
        self._sock = sock
        self._thread.start()
        self._ready.wait(10)
        if self._error is not None:
            raise self._error
        self.session.on_screen = self._on_screen
        return self

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}/"

    def _serve(self) -> None:
        from vlink.teleop.realtime import set_fifo

        set_fifo(max(self.session.cfg.loop.realtime_priority - 1, 0), "the web server")
        loop = asyncio.new_event_loop()
        self._loop = loop
        asyncio.set_event_loop(loop)
        app = web.Application()
        app.router.add_get("/", self._index)
        app.router.add_get("/static/{name}", self._static)
        app.router.add_get("/ws", self._ws)
        self._runner = web.AppRunner(app, handle_signals=False, access_log=None)
        try:
            loop.run_until_complete(self._runner.setup())
            site = web.SockSite(self._runner, self._sock)
            loop.run_until_complete(site.start())
        except BaseException as e:  # shown by start()
            self._error = e
            self._ready.set()
            return
        self._ready.set()
        loop.run_forever()
        loop.run_until_complete(self._runner.cleanup())
        loop.close()

    def close(self) -> None:
        loop = self._loop
        if loop is None or not self._thread.is_alive():
            return

        async def shut() -> None:
            for tab in list(self.tabs):
                with contextlib.suppress(Exception):
                    await tab.ws.close()
            loop.stop()

        asyncio.run_coroutine_threadsafe(shut(), loop)
        self._thread.join(timeout=5)

    # -- screens from the workers' threads ------------------------------------------------
    def _on_screen(self, sid: int, input_seq: int, t: float, data: bytes) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        msg = HEADER.pack(sid, input_seq & 0xFFFFFFFF, t) + data

        def put() -> None:
            for tab in self.tabs:
                if sid == 3 and not tab.show_experimenter:
                    continue
                tab.frames[sid] = msg
                tab.wake.set()

        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(put)

    # -- routes ---------------------------------------------------------------------------
    async def _index(self, request: web.Request) -> web.Response:
        html = (static_dir() / "index.html").read_text(encoding="utf-8")
        return web.Response(text=html, content_type="text/html")

    async def _static(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        kinds = {".js": "application/javascript", ".css": "text/css", ".png": "image/png"}
        kind = next((v for k, v in kinds.items() if name.endswith(k)), None)
        f = static_dir() / name
        if kind is None or "/" in name or not f.is_file():
            raise web.HTTPNotFound()
        return web.Response(body=f.read_bytes(), content_type=kind)

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(max_msg_size=1 << 20, heartbeat=5.0)
        await ws.prepare(request)
        if self.controller is None:
            role = "control"
        elif self.session.cfg.server.extra_tabs == "watch":
            role = "watch"
        else:
            await ws.send_str(json.dumps({"type": "refused", "why": "another tab controls"}))
            await ws.close()
            return ws
        tab = _Tab(ws, role, self.session.cfg.experimenter_view)
        self.tabs.append(tab)
        if role == "control":
            self.controller = tab
            self.session.inbox.attach()
        await ws.send_str(json.dumps({"type": "role", "role": role}))
        sender = asyncio.ensure_future(self._send_frames(tab))
        stater = asyncio.ensure_future(self._send_state(tab))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    self._on_message(tab, msg.data)
                elif msg.type in (WSMsgType.ERROR, WSMsgType.CLOSE):
                    break
        finally:
            sender.cancel()
            stater.cancel()
            self.tabs.remove(tab)
            if tab is self.controller:
                self.controller = None
                self.session.inbox.detach()
        return ws

    def _on_message(self, tab: _Tab, text: str) -> None:
        try:
            m = json.loads(text)
            kind = m["type"]
        except (ValueError, KeyError, TypeError):
            return  # not ours: ignored, as a page's garbage must not stop the server
        s = self.session
        if kind == "orbit":
            vals = [float(m.get(k, 0)) for k in ("yaw", "pitch", "dist")]
            if all(math.isfinite(v) for v in vals):
                s.orbit = tuple(vals)  # type: ignore[assignment]
        elif kind == "experimenter":
            tab.show_experimenter = bool(m.get("show")) and s.cfg.experimenter_view
            s.experimenter = any(t.show_experimenter for t in self.tabs)
        elif tab.role != "control":
            return
        elif kind == "keys":
            s.inbox.on_keys(list(m.get("down", [])), int(m.get("seq", 0)))
        elif kind == "gamepad":
            s.inbox.on_gamepad(
                [_num(a) for a in m.get("axes", [])], [_num(b) for b in m.get("buttons", [])],
                int(m.get("seq", 0)), bool(m.get("connected", True)),
            )  # fmt: skip
        elif kind == "cmd" and m.get("name") in ("start", "stop", "reset"):
            s.command(m["name"])

    async def _send_frames(self, tab: _Tab) -> None:
        while True:
            await tab.wake.wait()
            tab.wake.clear()
            frames, tab.frames = tab.frames, {}
            for data in frames.values():
                await tab.ws.send_bytes(data)

    async def _send_state(self, tab: _Tab) -> None:
        period = 1.0 / self.session.cfg.screens.rate_hz
        dev = self.session.master
        while True:
            st = self.session.state()
            st["type"], st["role"] = "state", tab.role
            st["rumble"] = dev.rumble() if tab.role == "control" and hasattr(dev, "rumble") else 0
            await tab.ws.send_str(json.dumps(st, allow_nan=False, default=_json_default))
            await asyncio.sleep(period)


def _num(x: Any) -> float:
    """A number from the page; JSON ``null`` (a NaN the page sent) stays NaN for the device
    to refuse."""
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _json_default(o: Any) -> Any:
    try:
        return float(o)
    except (TypeError, ValueError):
        return str(o)
