"""Figures readable on their own: zoom on short events, legends, drawing order."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from ursafe.detection.events import Event
from ursafe.detection.plots import _roughness, plot_estimates, zoom_window


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def test_zoom_window_on_a_short_contact_in_a_long_log() -> None:
    t = np.arange(0.0, 20.0, 0.002)
    assert zoom_window(t, [(6.0, 6.03)]) == pytest.approx((5.75, 6.63))
    assert zoom_window(t[:400], [(0.3, 0.33)]) is None  # the window is short already
    assert zoom_window(t) is None  # nothing to zoom on
    ev = [Event(12.0, 12.1, [2], "ndob", 0.0, 1), Event(8.0, 8.05, [3], "ndob", 0.0, 1)]
    assert zoom_window(t, None, ev) == pytest.approx((7.75, 8.65))  # the first event
    assert zoom_window(t, [(30.0, 31.0)]) is None  # a contact outside the log


def test_roughness_orders_noisy_before_smooth() -> None:
    r = np.random.default_rng(3)
    smooth = np.sin(np.linspace(0, 6, 1000))
    noisy = smooth + r.normal(0, 0.3, 1000)
    assert _roughness(noisy) > 10 * _roughness(smooth)


def test_a_short_contact_gets_a_zoom_column(tmp_path: Path) -> None:
    r = np.random.default_rng(4)
    t = np.arange(0.0, 20.0, 0.002)
    ext = np.zeros((t.size, 6))
    ext[(t >= 6.0) & (t <= 6.03), 1] = 100.0
    est = {"a": r.normal(0, 0.5, (t.size, 6)), "b": r.normal(0, 0.2, (t.size, 6))}
    th = {k: (-2 * np.ones(6), 2 * np.ones(6)) for k in est}
    ev = [Event(6.008, 6.05, [2], "a", 0.0, 1)]
    kw = dict(thresholds=th, events=ev, joints=[2, 4], collisions=[(6.0, 6.03)], tau_ext=ext)
    plot_estimates(tmp_path / "zoom.png", t, est, **kw)
    plot_estimates(tmp_path / "flat.png", t, est, zoom=None, **kw)
    wz, hz = _png_size(tmp_path / "zoom.png")
    wf, hf = _png_size(tmp_path / "flat.png")
    assert wz > wf * 1.3 and hz == hf
    with pytest.raises(ValueError, match="zoom"):
        plot_estimates(tmp_path / "bad.png", t, est, zoom="yes")
