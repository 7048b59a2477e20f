"""``refm view --serve``: the viewer page on a local http server, each group's panels built when first asked for.

For batches too large for one file: the page lists every group and fetches
``/groups/<n>.json`` when the user picks one. The server listens on
127.0.0.1 by default and answers only GET for the page and those paths.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from refm_opt.errors import InputError


class GroupCache:
    """Each group's JSON bytes, built once by ``build(n)`` (one build at a time)."""

    def __init__(self, count: int, build: Callable[[int], bytes]):
        self.count = count
        self._build = build
        self._done: dict[int, bytes] = {}
        self._lock = threading.Lock()

    def get(self, n: int) -> bytes:
        with self._lock:
            if n not in self._done:
                self._done[n] = self._build(n)
            return self._done[n]


def make_server(page: str, groups: GroupCache, host: str = "127.0.0.1", port: int = 0) -> ThreadingHTTPServer:
    """A server of ``page`` at ``/`` and the groups at ``/groups/<n>.json`` (``port`` 0: any free port)."""
    body = page.encode("utf-8")

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, format, *args):  # noqa: A002 - the base class's signature
            pass

        def _send(self, status: int, content: bytes, kind: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(content)))
            self.end_headers()
            try:
                self.wfile.write(content)
            except (BrokenPipeError, ConnectionResetError):  # the browser went away (a reload, a closed tab)
                pass

        def do_GET(self):  # noqa: N802 - http.server's name
            path = self.path.split("?", 1)[0]
            if path in ("/", "/index.html"):
                return self._send(200, body, "text/html; charset=utf-8")
            name = path.removeprefix("/groups/").removesuffix(".json")
            if path.startswith("/groups/") and path.endswith(".json") and name.isdigit() and int(name) < groups.count:
                try:
                    return self._send(200, groups.get(int(name)), "application/json")
                except InputError as exc:
                    return self._send(500, str(exc).encode("utf-8"), "text/plain; charset=utf-8")
            return self._send(404, b"not found", "text/plain")

    return ThreadingHTTPServer((host, port), Handler)
