"""The live view's HTTP server: the page, its script, and a server-sent event stream.

A :class:`ViewServer` serves, from daemon threads (the standard library's
:class:`~http.server.ThreadingHTTPServer`, nothing to install):

==================  =========================================================
``/``               the page (``static/index.html``)
``/view.js``        its canvas plotter and page logic (``static/view.js``)
``/view.css``       its style sheet
``/snapshot.json``  :meth:`~ursafe.live.view.core.LiveView.snapshot`, once
``/events``         ``text/event-stream``: the snapshot, then every
                    ``1 / rate`` seconds a delta
                    (:meth:`~ursafe.live.view.core.LiveView.delta`)
==================  =========================================================

One ticker thread builds each delta once, whatever the number of pages open, and
hands it to every stream's queue; a page that does not keep up loses deltas (it
gets a new snapshot when it reconnects), never holds the monitor. The server has
**no authentication**: it binds a loopback address unless told otherwise (the CLI
warns about any other), and on a loopback address it answers only requests whose
``Host`` is a loopback name (a web page elsewhere cannot read it through a DNS
name pointed at 127.0.0.1).
"""

from __future__ import annotations

import ipaddress
import queue
import socket
import socketserver
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import urlsplit

__all__ = ["ViewServer", "is_loopback", "parse_address", "static_file"]

#: the files served, by path: (file in static/, content type)
STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/view.js": ("view.js", "text/javascript; charset=utf-8"),
    "/view.css": ("view.css", "text/css; charset=utf-8"),
}
#: seconds between two keep-alive comments of an idle event stream
KEEPALIVE = 10.0
#: deltas queued per page before it is dropped from the stream
QUEUE = 16


def static_file(name: str) -> bytes:
    """A file of the package's ``static/`` folder (installed as package data)."""
    return resources.files("ursafe.live.view").joinpath("static", name).read_bytes()


def is_loopback(host: str) -> bool:
    """True when ``host`` is a loopback address or ``localhost`` (not resolved)."""
    h = host.strip("[]").lower()
    if h == "localhost" or h.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``[HOST:]PORT`` (an IPv6 host in brackets: ``[::1]:8080``) as ``(host, port)``.

    Raises
    ------
    ValueError
        Not of that form, or the port is not in 0..65535.
    """
    s = text.strip()
    host, sep, port = s.rpartition(":")
    if not sep:
        host, port = default_host, s
    elif host.startswith("["):
        if not host.endswith("]") or len(host) < 3:
            raise ValueError(f"{text!r}: expected [HOST:]PORT")
        host = host[1:-1]
    elif not host or ":" in host:
        raise ValueError(f"{text!r}: expected [HOST:]PORT (an IPv6 host in brackets)")
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{text!r}: the port must be a number 0..65535")
    return host, int(port)


def _end(q: queue.Queue[bytes | None]) -> None:
    """Tell a stream's handler to end: its queue emptied, then None."""
    with q.mutex:
        q.queue.clear()
    q.put_nowait(None)


class _HTTPServer(ThreadingHTTPServer):
    daemon_threads = True
    view_server: ViewServer

    def server_bind(self) -> None:
        # HTTPServer.server_bind asks the DNS for the host's full name: not needed here
        socketserver.TCPServer.server_bind(self)
        host, port = self.server_address[:2]
        self.server_name = str(host)
        self.server_port = int(port)

    def handle_error(self, request: Any, client_address: Any) -> None:
        pass  # a page that went away mid-write: nothing to report


class _Handler(BaseHTTPRequestHandler):
    server: _HTTPServer
    server_version = "ursafe-live-view"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - base signature
        pass  # the monitor's stderr is for the monitor

    def _allowed_host(self) -> bool:
        vs = self.server.view_server
        if not vs.loopback:
            return True
        host = self.headers.get("Host", "")
        if not host:  # a tool that names no host (browsers always do)
            return True
        try:
            name = urlsplit(f"//{host}").hostname or ""
        except ValueError:
            return False
        return is_loopback(name)

    def _send(self, code: int, body: bytes, ctype: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def do_HEAD(self) -> None:  # noqa: N802 - http.server's name
        self.do_GET()

    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        if not self._allowed_host():
            self._send(403, b"forbidden: not a loopback host name\n", "text/plain")
            return
        path = urlsplit(self.path).path
        vs = self.server.view_server
        if path in STATIC:
            name, ctype = STATIC[path]
            self._send(200, static_file(name), ctype)
        elif path == "/snapshot.json":
            self._send(200, vs.view.encode(vs.view.snapshot()), "application/json")
        elif path == "/events":
            self._stream(vs)
        else:
            self._send(404, b"not found\n", "text/plain")

    def _stream(self, vs: ViewServer) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        if self.command == "HEAD":
            return
        q, first = vs.subscribe()
        try:
            self.wfile.write(b"retry: 2000\n")
            self.wfile.write(b"data: " + first + b"\n\n")
            while True:
                try:
                    msg = q.get(timeout=KEEPALIVE)
                except queue.Empty:
                    self.wfile.write(b": keep-alive\n\n")
                    continue
                if msg is None:  # the server closes
                    return
                self.wfile.write(b"data: " + msg + b"\n\n")
        except OSError:
            return  # the page went away
        finally:
            vs.unsubscribe(q)


class ViewServer:
    """Serve a :class:`~ursafe.live.view.core.LiveView` on ``host:port`` (module
    docstring); bound and running once made (:class:`OSError` when it cannot bind)."""

    def __init__(self, view: Any, host: str = "127.0.0.1", port: int = 0) -> None:
        self.view = view
        self.loopback = is_loopback(host)
        cls: type[_HTTPServer] = _HTTPServer
        if ":" in host:  # an IPv6 address
            cls = type("_HTTPServer6", (_HTTPServer,), {"address_family": socket.AF_INET6})
        self._httpd = cls((host, port), _Handler)
        self._httpd.view_server = self
        self.host = host
        self.port = int(self._httpd.server_address[1])
        shown = f"[{host}]" if ":" in host else host
        #: the page's address
        self.url = f"http://{shown}:{self.port}/"
        self._subs: list[queue.Queue[bytes | None]] = []
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._serving = threading.Thread(
            target=self._httpd.serve_forever,
            kwargs={"poll_interval": 0.1},
            name="ursafe-view-http",
            daemon=True,
        )
        self._ticker = threading.Thread(target=self._tick, name="ursafe-view-tick", daemon=True)
        self._serving.start()
        self._ticker.start()

    def subscribe(self) -> tuple[queue.Queue[bytes | None], bytes]:
        """A new stream's queue and its first message (the snapshot, encoded)."""
        q: queue.Queue[bytes | None] = queue.Queue(maxsize=QUEUE)
        with self._lock:  # no delta goes out between the snapshot and the queue's joining
            first = self.view.encode(self.view.snapshot())
            if self._closed.is_set():
                q.put_nowait(None)
            self._subs.append(q)
        return q, first

    def unsubscribe(self, q: queue.Queue[bytes | None]) -> None:
        with self._lock:
            if q in self._subs:
                self._subs.remove(q)

    def _tick(self) -> None:
        period = 1.0 / self.view.rate
        while not self._closed.wait(period):
            with self._lock:
                doc = self.view.delta()  # the bins move on even with no page open
                if not self._subs:
                    continue
                time.sleep(0)  # the monitor's thread first, if it waits (core module)
                msg = self.view.encode(doc)
                for q in list(self._subs):
                    try:
                        q.put_nowait(msg)
                    except queue.Full:  # a page that does not keep up: dropped
                        self._subs.remove(q)
                        _end(q)

    def close(self) -> None:
        """Stop serving: the streams end, the port is closed; threads joined briefly."""
        if self._closed.is_set():
            return
        self._closed.set()
        with self._lock:
            for q in self._subs:
                _end(q)
        self._httpd.shutdown()
        self._httpd.server_close()
        self._ticker.join(2.0)
        self._serving.join(2.0)
