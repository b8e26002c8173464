"""The live view served from a process of its own.

A server in the monitor's own process, even one that gives the interpreter's lock away
between its steps, holds that lock while it reduces samples to bins and encodes JSON:
a packet arriving then waits for it. :class:`ViewProcess` (what
:meth:`~ursafe.live.view.core.LiveView.start` makes by default) moves the server out:

* the ring the monitor's loop writes (time stamps, generations, estimates, bounds) is
  placed in memory both processes map (a file in ``/dev/shm``, unlinked as soon as the
  server's process has mapped it), with a header the loop writes after each sample's
  slot: the samples written, the last time stamp, the samples the view could not take,
  the stream's counters (:data:`~ursafe.live.view.core.STREAM_FIELDS`);
* the rare items (an onset, a closed event, a status line; a span when it opens and,
  once a second, the spans whose end changed; the drift and payload when they change)
  go as JSON lines through a pipe the loop writes without ever waiting: a full pipe
  keeps the bytes for the next sample, and past :data:`MAX_PENDING` bytes new items
  are counted (:attr:`ViewProcess.dropped`) and not sent;
* the server's process (``python -m ursafe.live.view.process``, at a lower priority)
  runs a mirror of the view over that memory and the
  :class:`~ursafe.live.view.server.ViewServer`; it ends when the pipe closes (the
  monitor ended or died).
"""

from __future__ import annotations

import json
import math
import mmap
import operator
import os
import select
import subprocess
import sys
import tempfile
import time
from collections import OrderedDict, deque
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ursafe.live.view.bins import plain
from ursafe.live.view.core import STREAM_FIELDS, LiveView

__all__ = ["MAX_PENDING", "ViewProcess", "layout"]

#: bytes of items waiting for the pipe past which new items are dropped (counted)
MAX_PENDING = 1 << 20
#: seconds the server's process has to bind its address and answer
START_TIMEOUT = 30.0
#: seconds :meth:`ViewProcess.close` waits for the pipe to take what is pending
CLOSE_FLUSH = 0.5
_HEAD = ("n", "errors")
_stream = operator.attrgetter(*STREAM_FIELDS)


def layout(cap: int, n_labels: int, n_joints: int) -> dict[str, tuple[int, str, tuple[int, ...]]]:
    """The shared arrays: name -> (byte offset, dtype, shape), each 64-byte aligned."""
    parts = [
        ("head", "<i8", (len(_HEAD),)),
        ("t_last", "<f8", (1,)),
        ("stats", "<i8", (len(STREAM_FIELDS),)),
        ("t", "<f8", (cap,)),
        ("g", "<i8", (cap,)),
        ("est", "<f8", (cap, n_labels, n_joints)),
        ("lo", "<f8", (cap, n_labels, n_joints)),
        ("hi", "<f8", (cap, n_labels, n_joints)),
    ]
    out: dict[str, tuple[int, str, tuple[int, ...]]] = {}
    off = 0
    for name, dt, shape in parts:
        out[name] = (off, dt, shape)
        off += -(-(np.dtype(dt).itemsize * math.prod(shape)) // 64) * 64
    out["_size"] = (off, "", ())
    return out


def _arrays(buf: Any, lay: dict[str, tuple[int, str, tuple[int, ...]]]) -> dict[str, NDArray[Any]]:
    return {
        name: np.frombuffer(buf, dtype=dt, count=math.prod(shape), offset=off).reshape(shape)
        for name, (off, dt, shape) in lay.items()
        if name != "_size"
    }


def _shm_dir() -> str:
    return "/dev/shm" if os.path.isdir("/dev/shm") else tempfile.gettempdir()


def _span_key(span: Any) -> tuple[Any, ...]:
    return (span.reason, span.t_from, span.t_to, span.wall_to, span.fault, span.count)


class ViewProcess:
    """The server of ``view`` in a process of its own (module docstring); bound and
    serving once made.

    Raises
    ------
    OSError
        The address cannot be bound (the server's process says why), or the process
        did not start within :data:`START_TIMEOUT` seconds.
    """

    def __init__(self, view: LiveView, host: str = "127.0.0.1", port: int = 0) -> None:
        self.view = view
        self.host = host
        #: items not sent because the server's process did not keep up
        self.dropped = 0
        self._out = bytearray()
        self._dead = False
        self._spans_sent: dict[int, tuple[Any, ...]] = {}
        self._drift_sent: Any = None
        self._payload_sent: Any = None
        lay = layout(view._cap, len(view.labels), view.n_joints)
        size = lay["_size"][0]
        fd, path = tempfile.mkstemp(prefix="ursafe-view-", dir=_shm_dir())
        try:
            try:
                os.ftruncate(fd, size)
                self._mm = mmap.mmap(fd, size)
            finally:
                os.close(fd)
            self._shared = _arrays(self._mm, lay)
            self._proc = self._spawn(view, host, port, path, lay)
            reply = self._reply()
        except BaseException:
            if getattr(self, "_proc", None) is not None:
                self._stop()
            self._unmap()
            raise
        finally:
            os.unlink(path)  # both processes have it mapped (or the start failed)
        if "error" in reply:
            self._stop()
            self._unmap()
            raise OSError(reply.get("errno") or 0, str(reply["error"]))
        try:
            self.url = str(reply["url"])
            self.port = int(reply["port"])
            assert self._proc.stdin is not None
            self._fd = self._proc.stdin.fileno()
            os.set_blocking(self._fd, False)
            view._share(self._shared, self)
        except BaseException as exc:
            self._stop()
            if view._link is self:
                view._unshare()
            self._unmap()
            if isinstance(exc, KeyError | ValueError | TypeError):
                raise OSError(f"the live view's process answered {reply!r}") from None
            raise

    # ------------------------------------------------------------------ start
    def _spawn(
        self,
        view: LiveView,
        host: str,
        port: int,
        path: str,
        lay: dict[str, tuple[int, str, tuple[int, ...]]],
    ) -> subprocess.Popen[bytes]:
        spec = {
            "labels": view.labels,
            "n_joints": view.n_joints,
            "window": view.window,
            "bins": view.n_bins,
            "rate": view.rate,
            "cap": view._cap,
            "age": view._clock() - view._t0,
            "path": path,
            "host": host,
            "port": port,
            "layout": {k: [o, d, list(s)] for k, (o, d, s) in lay.items()},
        }
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(__file__))))
        env = dict(os.environ)
        env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
        return subprocess.Popen(
            [sys.executable, "-m", "ursafe.live.view.process", json.dumps(spec)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            close_fds=True,
            # its own session: a Ctrl-C at the terminal stops the monitor, which then
            # closes the pipe; the server ends after the monitor's last update
            start_new_session=True,
        )

    def _reply(self) -> dict[str, Any]:
        """The server's first line: ``{"url", "port"}`` or ``{"error", "errno"}``."""
        out = self._proc.stdout
        assert out is not None
        t_end = time.monotonic() + START_TIMEOUT
        line = b""
        while not line.endswith(b"\n"):
            left = t_end - time.monotonic()
            ready, _, _ = select.select([out], [], [], max(0.0, left))
            if not ready:
                self._stop()
                raise OSError(f"the live view's process did not start within {START_TIMEOUT:g} s")
            chunk = os.read(out.fileno(), 4096)
            if not chunk:
                self._stop()
                raise OSError(f"the live view's process ended at start (exit {self._proc.wait()})")
            line += chunk
        try:
            reply = json.loads(line.decode())
        except ValueError:
            reply = None
        if not isinstance(reply, dict) or not ("error" in reply or "url" in reply):
            self._stop()
            raise OSError(f"the live view's process answered {line[:200]!r}")
        return reply

    # ------------------------------------------------------------------ the loop's side
    def wrote(self, n: int, t: float, errors: int, stats: Any) -> None:
        """A sample's slot is complete: the header after it (``n`` last)."""
        sh = self._shared
        sh["t_last"][0] = t
        if stats is not None:
            sh["stats"][:] = _stream(stats)
        head = sh["head"]
        head[1] = errors
        head[0] = n
        if self._out:
            self._flush()

    def _counters(self) -> None:
        """The stream's counters now (they change without samples: a lost stream)."""
        stats = self.view._stats
        if stats is not None and self._shared:
            self._shared["stats"][:] = _stream(stats)

    def item(self, kind: str, item: dict[str, Any]) -> None:
        """An onset, event or status line for the page (and the counters now)."""
        self._counters()
        self._send({"k": kind, "item": item})

    def state(self, drift: Any, payload: str | None, spans: Any) -> None:
        """The spans whose end changed, and drift and payload when they changed (and the
        counters now)."""
        self._counters()
        kept = list(spans)
        for seq, wall, span in kept:
            key = _span_key(span)
            if self._spans_sent.get(seq) != key:
                self._spans_sent[seq] = key
                self._send({"k": "span", "item": LiveView._span_item(seq, wall, span)})
        if len(self._spans_sent) > 2 * len(kept) + 16:  # forget the spans no longer kept
            seqs = {seq for seq, _, _ in kept}
            self._spans_sent = {k: v for k, v in self._spans_sent.items() if k in seqs}
        drift = plain(drift)
        if drift != self._drift_sent or payload != self._payload_sent:
            self._drift_sent, self._payload_sent = drift, payload
            self._send({"k": "state", "drift": drift, "payload": payload})

    def _send(self, msg: dict[str, Any]) -> None:
        if self._dead:
            return
        if len(self._out) > MAX_PENDING:
            self.dropped += 1
            return
        try:
            self._out += json.dumps(msg, separators=(",", ":"), allow_nan=False).encode() + b"\n"
        except (TypeError, ValueError):
            self.dropped += 1
            return
        self._flush()

    def _flush(self) -> None:
        """Write what the pipe takes now; the rest waits (never blocks)."""
        try:
            n = os.write(self._fd, self._out)
        except BlockingIOError:
            return
        except OSError:  # the server's process is gone: nothing more to send
            self._dead = True
            self._out.clear()
            return
        del self._out[:n]

    # ------------------------------------------------------------------ the end
    def _stop(self) -> None:
        proc = self._proc
        for f in (proc.stdin, proc.stdout):
            try:
                if f is not None:
                    f.close()
            except OSError:
                pass
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()

    def close(self) -> None:
        """The server's process ends (its port closed); the view keeps its ring."""
        if self._dead and not self._shared:
            return
        if self.view._link is self:
            self.view._unshare()
        t_end = time.monotonic() + CLOSE_FLUSH
        while self._out and not self._dead:  # what is pending, for a short while at most
            left = t_end - time.monotonic()
            if left <= 0:
                break
            try:
                select.select([], [self._fd], [], left)
            except (OSError, ValueError):
                break
            self._flush()
        self._dead = True
        self._stop()
        self._unmap()

    def _unmap(self) -> None:
        self._shared = {}
        mm = getattr(self, "_mm", None)
        if mm is not None and not mm.closed:
            mm.close()


class _Mirror(LiveView):
    """The view in the server's process: the ring and header in shared memory, the
    items from the pipe; its documents as the monitor's own view would build them."""

    def __init__(self, spec: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> None:
        super().__init__(
            spec["labels"], spec["n_joints"], spec["window"], bins=spec["bins"], rate=spec["rate"]
        )
        if self._cap != spec["cap"]:  # the same ring, or the slots would not match
            self._cap = int(spec["cap"])
            self._margin = self._cap // 5
        self._t0 = self._clock() - float(spec["age"])
        self._t, self._g = arrays["t"], arrays["g"]
        self._est, self._lo, self._hi = arrays["est"], arrays["lo"], arrays["hi"]
        self._head, self._t_last, self._counts = arrays["head"], arrays["t_last"], arrays["stats"]
        self._span_items_by_seq: OrderedDict[int, dict[str, Any]] = OrderedDict()

    def apply(self, msg: dict[str, Any]) -> None:
        """One line of the pipe."""
        kind = msg.get("k")
        if kind in ("onset", "event", "status"):
            item = msg["item"]
            into = {"onset": self._onsets, "event": self._events, "status": self._status}[kind]
            into.append((int(item["i"]), item))
        elif kind == "span":
            item = msg["item"]
            kept = self._span_items_by_seq
            kept[int(item["i"])] = item
            while len(kept) > (self._spans.maxlen or len(kept)):
                kept.popitem(last=False)
            self._spans = deque(((s, 0.0, x) for s, x in kept.items()), maxlen=self._spans.maxlen)
        elif kind == "state":
            self._drift = msg.get("drift") or []
            self._payload_text = msg.get("payload")

    def _span_items(self, kept: list[Any]) -> list[dict[str, Any]]:
        return [x for _, _, x in kept]

    def _document(self, full: bool) -> dict[str, Any]:
        n = int(self._head[0])  # first: every slot below it is complete
        self._errors = int(self._head[1])
        self._t_prev = float(self._t_last[0])
        self._stats = SimpleNamespace(
            **dict(zip(STREAM_FIELDS, self._counts.tolist(), strict=True))
        )
        self._n = n
        return super()._document(full)


def main(argv: list[str]) -> int:
    """The server's process: map the ring, bind, answer one line, serve until the pipe
    closes."""
    import signal

    from ursafe.live.view.server import ViewServer

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # it ends when the monitor's pipe closes
    spec = json.loads(argv[1])
    lay = {k: (int(o), str(d), tuple(s)) for k, (o, d, s) in spec["layout"].items()}
    with open(spec["path"], "r+b") as f:
        mm = mmap.mmap(f.fileno(), lay["_size"][0])
    view = _Mirror(spec, _arrays(mm, lay))
    try:
        os.nice(10)  # best effort: the monitor first
    except OSError:
        pass
    try:
        server = ViewServer(view, spec["host"], int(spec["port"]))
    except OSError as exc:
        print(json.dumps({"error": exc.strerror or str(exc), "errno": exc.errno}), flush=True)
        return 0
    print(json.dumps({"url": server.url, "port": server.port}), flush=True)
    try:
        for line in sys.stdin.buffer:
            try:
                view.apply(json.loads(line))
            except (ValueError, KeyError, TypeError):
                continue  # a line it cannot read: the page misses that item only
    finally:
        server.close()
    return 0


if __name__ == "__main__":  # pragma: no cover - the server's process
    sys.exit(main(sys.argv))
