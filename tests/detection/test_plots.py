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


def _rgba(c: object) -> tuple[float, ...]:
    from matplotlib.colors import to_rgba

    return tuple(round(x, 6) for x in to_rgba(c))


def _line_colours(fig: object) -> dict[str, tuple[float, ...]]:
    """label -> colour of the solid lines of a figure's legend (the figure's, else the axes')."""
    out: dict[str, tuple[float, ...]] = {}
    legends = list(fig.legends) or [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    for leg in legends:
        for h, txt in zip(leg.legend_handles, leg.get_texts(), strict=True):
            if hasattr(h, "get_color") and h.get_linestyle() in ("-", "solid"):
                out.setdefault(txt.get_text(), _rgba(h.get_color()))
    return out


def _campaign(labels: list[str]) -> object:
    from types import SimpleNamespace

    curve = [{"force_center": f, "rate": 0.5, "delay_median_ms": 20.0} for f in (20.0, 80.0)]
    stats = {lab: {k: {"curve": curve, "n": 2} for k in ("hard", "soft")} for lab in labels}
    return SimpleNamespace(labels=labels, stats=stats)


def test_a_detector_has_one_colour_in_every_figure() -> None:
    """The same label is drawn in the same colour whichever detectors a figure shows."""
    from ursafe.detection.plots import estimates_figure
    from ursafe.workflows.evaluate_report import campaign_figure

    r = np.random.default_rng(5)
    t = np.arange(0.0, 4.0, 0.01)

    def est(labels: list[str]) -> dict[str, np.ndarray]:
        return {lab: r.normal(0, 1, (t.size, 6)) for lab in labels}

    figs = [
        estimates_figure(t, est(["ndob:beta=30", "ndob:beta=5", "ur"]), joints=[1]),
        estimates_figure(t, est(["ur", "momentum"]), joints=[1]),
        estimates_figure(t, est(["ndob:beta=5", "ndob:beta=30", "ndob:beta=60"]), joints=[1]),
        campaign_figure(
            _campaign(["momentum", "ndob:beta=5", "ur", "ndob+ndob:beta=5"]), "rate", "rate"
        ),  # fmt: skip
    ]
    seen: dict[str, set[tuple[float, ...]]] = {}
    for fig in figs:
        colours = _line_colours(fig)
        assert len(set(colours.values())) == len(colours), colours  # distinct in a figure
        for lab, c in colours.items():
            seen.setdefault(lab, set()).add(c)
    assert {"ur", "ndob:beta=5", "ndob:beta=30", "momentum"} <= set(seen)
    assert all(len(c) == 1 for c in seen.values()), seen
    assert len({next(iter(c)) for c in seen.values()}) == len(seen)  # no two labels alike


def test_the_study_figures_need_no_colour_reassignment() -> None:
    """The reproduction's and the campaign's detector sets each get every label's own
    colour (no two of a figure share a hash), all different within the figure."""
    from ursafe.config import load_config
    from ursafe.detection.plots import detector_color, detector_colors
    from ursafe.workflows.case_study import (
        COLLISION_FIGURE_DETECTORS,
        FIGURE_TUNINGS,
        TABLE_DETECTORS,
    )

    ev = load_config()["evaluate"]
    duals = ["+".join(p.strip() for p in d.split(",")) for d in ev["dual"]]
    sets = [*FIGURE_TUNINGS.values(), list(COLLISION_FIGURE_DETECTORS), TABLE_DETECTORS,
            [*ev["detectors"], *duals]]  # fmt: skip
    for labels in sets:
        got = detector_colors(labels)
        assert got == {lab: detector_color(lab) for lab in labels}
        assert len(set(got.values())) == len(labels), labels


def test_colliding_labels_are_told_apart_in_one_figure() -> None:
    from ursafe.detection.plots import BASE_COLORS, VARIANT_COLORS, _variant_index

    labels = [f"ndob:beta={b}" for b in range(1, 200)]
    k = _variant_index(labels[0])
    twin = next(lab for lab in labels[1:] if _variant_index(lab) == k)
    from ursafe.detection.plots import detector_colors

    got = detector_colors([twin, labels[0], "ndob"])
    assert got["ndob"] == BASE_COLORS["ndob"]
    assert got[labels[0]] != got[twin]
    assert got[labels[0]] == VARIANT_COLORS[k]  # the shorter label keeps its colour


def test_the_legend_patches_are_the_event_shading(tmp_path: Path) -> None:
    """Without ground truth, each detector's events are shaded in its colour and the
    legend has a patch of exactly that colour (and opacity) for it."""
    from matplotlib.patches import Rectangle

    from ursafe.detection.plots import estimates_figure

    r = np.random.default_rng(6)
    t = np.arange(0.0, 20.0, 0.002)
    est = {"ndob": r.normal(0, 0.5, (t.size, 6)), "ndob:beta=5": r.normal(0, 0.2, (t.size, 6))}
    ev = [Event(6.0, 6.2, [2], "ndob", 0.0, 1), Event(6.1, 6.4, [2], "ndob:beta=5", 0.0, 1),
          Event(9.0, 9.1, [2], "ur", 0.0, 1)]  # fmt: skip
    fig = estimates_figure(t, est, events=ev, joints=[2])
    shading = {
        _rgba(p.get_facecolor())
        for ax in fig.axes
        for p in ax.patches
        if p.get_facecolor()[3] > 0  # not the open "zoomed range" frame
    }
    (leg,) = fig.legends
    patches = {
        txt.get_text(): _rgba(h.get_facecolor())
        for h, txt in zip(leg.legend_handles, leg.get_texts(), strict=True)
        if isinstance(h, Rectangle) and h.get_facecolor()[3] > 0
    }
    assert set(patches) == {"ndob: detected event", "ndob:beta=5: detected event",
                            "ur: detected event"}  # fmt: skip
    assert set(patches.values()) == shading
    assert len(shading) == 3


def test_zoom_panels_have_a_y_label_and_the_time_offset() -> None:
    from ursafe.detection.plots import estimates_figure

    t = np.arange(100.0, 120.0, 0.002)
    ext = np.zeros((t.size, 6))
    ext[(t >= 106.0) & (t <= 106.03), 1] = 100.0
    est = {"ndob": ext + 0.1}
    fig = estimates_figure(t, est, joints=[2, 4], collisions=[(106.0, 106.03)], tau_ext=ext)
    axes = np.array(fig.axes).reshape(2, 2)
    for ax in axes[:, 1]:  # the zoom column
        assert ax.get_ylabel().endswith("[N m]")
    assert axes[-1, 1].get_xlabel() == axes[-1, 0].get_xlabel() == "time [s] (from 100.000 s)"


def test_event_notes_are_readable_and_do_not_overlap() -> None:
    """Notes of close events (the link and force of each) are horizontal, of a readable
    size and never drawn over one another."""
    from ursafe.detection.plots import NOTE_FONTSIZE, estimates_figure

    t = np.arange(0.0, 20.0, 0.002)
    est = {"ndob": np.zeros((t.size, 6))}
    notes = [(5.0 + 0.3 * k, f"link {k % 6 + 1} (or 5/6), |F| {40 + k} N") for k in range(12)]
    fig = estimates_figure(t, est, notes=notes, zoom=None)
    ax = fig.axes[0]
    texts = [x for x in ax.texts if "link" in x.get_text() or "more" in x.get_text()]
    assert texts
    renderer = fig.canvas.get_renderer()
    boxes = [x.get_window_extent(renderer) for x in texts]
    for x in texts:
        assert x.get_fontsize() >= 7 and x.get_fontsize() == NOTE_FONTSIZE
        assert x.get_rotation() == 0
    for i, a in enumerate(boxes):
        for b in boxes[i + 1 :]:
            assert not a.overlaps(b), (a, b)
    shown = sum("link" in x.get_text() for x in texts)
    more = [x.get_text() for x in texts if "more" in x.get_text()]
    assert shown == 12 or more == [f"+{12 - shown} more event notes (see the report)"]
