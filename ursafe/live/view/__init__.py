"""A live view of ``ursafe monitor``: a local web page, updated a few times a second.

``ursafe monitor HOST ... --view [HOST:]PORT`` serves it (docs/monitor.md, "Live
view"); in a program::

    from ursafe.live.view import LiveView

    view = LiveView(detector.labels, detector.n, window=10.0, detector=detector)
    url = view.start("127.0.0.1", 0)  # a free port
    try:
        run_live(source, detector=detector, on_sample=view.on_sample,
                 on_onset=view.on_onset, on_event=view.on_event,
                 on_fault=view.on_fault, on_status=view.on_status)
    finally:
        view.close()

The page shows, per joint, each detector's estimate against its band over the last
``window`` seconds, the collisions as they are declared and the events as they
close (joints, contact link, force), the spans not evaluated, the stream's counters
(missed, invalid samples ...), the payload and the drift. :class:`LiveView` keeps
the state (:mod:`ursafe.live.view.core`: its callbacks cost the monitor's loop a
few array copies), :class:`~ursafe.live.view.server.ViewServer` serves it
(:mod:`ursafe.live.view.server`: standard library only, no authentication, loopback
by default); the page's plotter is the package's own ``static/view.js``.
"""

from __future__ import annotations

from ursafe.live.view.core import STREAM_FIELDS, LiveView
from ursafe.live.view.server import ViewServer, is_loopback, parse_address

__all__ = ["STREAM_FIELDS", "LiveView", "ViewServer", "is_loopback", "parse_address"]
