"""The NASA-TLX form in the browser: a small aiohttp page served on 127.0.0.1 only.

``GET /`` shows the six subscales (21 marks each, 0-100 in steps of 5, as on the paper
form) and the 15 pairwise comparisons in the order given (random per form,
:func:`vlink.userstudy.tlx.pair_order`), every answer ``required``: the browser refuses a
half-filled form. ``POST /submit`` validates everything again on the server (a TLXError
answers 400 with its one-line message, nothing is saved), hands the answer to
``on_submit`` (which saves it) and shows a thank-you page (``id="done"``); a second
submission of the same form is refused (409). A closed tab loses nothing: opening the
address again shows the same form, until it is submitted.
"""

from __future__ import annotations

import asyncio
import html
import threading
from collections.abc import Callable, Sequence

from aiohttp import web

from vlink.userstudy.tlx import QUESTIONS, SUBSCALES, TLXAnswer, TLXError, pair_key

HOST = "127.0.0.1"
LABELS = {
    "mental": "Mental demand",
    "physical": "Physical demand",
    "temporal": "Temporal demand",
    "performance": "Performance",
    "effort": "Effort",
    "frustration": "Frustration",
}

_STYLE = """body{font-family:sans-serif;max-width:52em;margin:1em auto}
fieldset{margin:.6em 0}.marks label{display:inline-block;width:2.2em;text-align:center;
font-size:.7em}.pair label{margin-right:2em}"""


def render_form(title: str, order: Sequence[tuple[str, str]]) -> str:
    """The form's HTML: ratings then the pairs in ``order``, each answer required."""
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
        f"</title><style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1>",
        "<form id='tlx' method='post' action='/submit'>",
        "<h2>How was the task you just did?</h2>",
    ]
    for s in SUBSCALES:
        marks = "".join(
            f"<label><input type='radio' name='rating-{s}' value='{v}' id='rating-{s}-{v}'"
            f"{' required' if v == 0 else ''}><br>{v}</label>"
            for v in range(0, 101, 5)
        )
        parts.append(
            f"<fieldset class='rating' id='fs-{s}'><legend>{html.escape(QUESTIONS[s])}"
            f"</legend><div class='marks'>{marks}</div></fieldset>"
        )
    parts.append("<h2>Which of the two contributed more to the workload of the task?</h2>")
    for k, (a, b) in enumerate(order):
        key = pair_key(a, b)
        opts = "".join(
            f"<label><input type='radio' name='pair-{key}' value='{x}' id='pair-{key}-{x}'"
            f"{' required' if i == 0 else ''}> {LABELS[x]}</label>"
            for i, x in enumerate((a, b))
        )
        parts.append(
            f"<fieldset class='pair' data-pair='{key}' data-left='{a}' "
            f"data-right='{b}' id='pair-{k}'>{opts}</fieldset>"
        )
    parts.append("<button type='submit' id='submit'>Submit</button></form></body></html>")
    return "\n".join(parts)


def parse_submission(fields: dict[str, str], order: Sequence[tuple[str, str]]) -> TLXAnswer:
    """The answer in the posted ``fields``; TLXError naming what is missing or wrong."""
    ratings = {}
    for s in SUBSCALES:
        raw = fields.get(f"rating-{s}")
        if raw is None or raw == "":
            raise TLXError(f"NASA-TLX rating {s} is not answered")
        try:
            ratings[s] = int(raw)
        except ValueError:
            raise TLXError(f"NASA-TLX rating {s}={raw!r} is not a number") from None
    choices = {}
    for a, b in order:
        key = pair_key(a, b)
        pick = fields.get(f"pair-{key}")
        if not pick:
            raise TLXError(f"NASA-TLX comparison {key} is not answered")
        choices[key] = pick
    return TLXAnswer(ratings, choices, tuple(order))


class TLXForm:
    """One NASA-TLX form, served until it is submitted (module docstring).

    Args:
        order: the 15 pairs as (left, right), in the order to show them.
        on_submit: called once with the valid answer (on the server's thread).
        title: the page's heading (e.g. the condition just finished, never a name).
        port: 0 for any free port.
    """

    def __init__(
        self,
        order: Sequence[tuple[str, str]],
        on_submit: Callable[[TLXAnswer], None],
        title: str = "NASA-TLX",
        port: int = 0,
    ) -> None:
        self.order, self.on_submit, self.title, self.port = list(order), on_submit, title, port
        self.answer: TLXAnswer | None = None
        self.submitted = threading.Event()
        self._ready = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}/"

    def start(self) -> TLXForm:
        self._thread = threading.Thread(target=self._serve, name="vlink-tlx-form", daemon=True)
        self._thread.start()
        self._ready.wait(10)
        return self

    def wait(self, timeout: float | None = None) -> TLXAnswer | None:
        """Block until the form is submitted (or ``timeout`` [s]); the answer or None."""
        self.submitted.wait(timeout)
        return self.answer

    def close(self) -> None:
        if self._loop is not None and self._runner is not None:
            fut = asyncio.run_coroutine_threadsafe(self._runner.cleanup(), self._loop)
            fut.result(10)
            self._loop.call_soon_threadsafe(self._loop.stop)
        if self._thread is not None:
            self._thread.join(10)

    def __enter__(self) -> TLXForm:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _serve(self) -> None:
        self._loop = loop = asyncio.new_event_loop()
        app = web.Application()
        app.router.add_get("/", self._index)
        app.router.add_post("/submit", self._submit)
        self._runner = web.AppRunner(app, access_log=None)
        loop.run_until_complete(self._runner.setup())
        site = web.TCPSite(self._runner, HOST, self.port)
        loop.run_until_complete(site.start())
        self.port = site._server.sockets[0].getsockname()[1]  # type: ignore[union-attr]
        self._ready.set()
        loop.run_forever()
        loop.close()

    async def _index(self, request: web.Request) -> web.Response:
        if self.answer is not None:
            return web.Response(text=_done_page(), content_type="text/html")
        return web.Response(text=render_form(self.title, self.order), content_type="text/html")

    async def _submit(self, request: web.Request) -> web.Response:
        if self.answer is not None:
            return web.Response(status=409, text="this NASA-TLX was submitted already")
        fields = {k: str(v) for k, v in (await request.post()).items()}
        try:
            answer = parse_submission(fields, self.order)
        except TLXError as e:
            return web.Response(status=400, text=str(e))
        self.on_submit(answer)
        self.answer = answer
        self.submitted.set()
        return web.Response(text=_done_page(), content_type="text/html")


def _done_page() -> str:
    return (
        "<!doctype html><html><head><meta charset='utf-8'><title>Thank you</title></head>"
        "<body><h1 id='done'>Thank you: your answers are saved.</h1></body></html>"
    )
