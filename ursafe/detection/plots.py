"""Figures in the style of the paper's Figures 3-8 (matplotlib, Agg backend).

* :func:`plot_estimates`: disturbance estimates per joint for several observers or
  tunings (Figures 3-6), optionally with each detector's thresholds (dashed),
  detection instants (dotted vertical lines) and ground-truth collision intervals
  (shaded) (Figures 7-8).

Each figure is meant to be readable on its own: a legend above the panels (never on
the data) names every trace and explains the dashed, dotted and shaded marks;
overlapping traces are drawn roughest first, so a smoother estimate stays visible on
top of a noisier one; the ground-truth external torque is drawn over the estimates;
and a short event in a long window gets a zoomed panel beside the full view (with its
own y label and the same time origin as the full view).

Every figure of a detector draws it in the colour :func:`detector_color` gives its
label (the campaign curves of ``ursafe evaluate`` too), so ``ur`` or ``ndob:beta=5``
look the same from one figure to the next; a detected event is shaded in its detector's
colour and the legend's patch for it is that shading's colour.
"""

from __future__ import annotations

import os
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError
from ursafe.io import atomic_path

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "BASE_COLORS",
    "detector_color",
    "detector_colors",
    "estimates_figure",
    "plot_estimates",
    "zoom_window",
]

#: Seconds after a contact excluded from the per-trace band (the estimates decay).
SETTLE = 0.5

#: The colour of each observer's default label and of the Eq. (38) baseline ``ur``, in
#: every figure (the estimates, the campaign curves).
BASE_COLORS: dict[str, str] = {
    "ndob": "#1f77b4",
    "momentum": "#ff7f0e",
    "ur": "#2ca02c",
    "kalman": "#9467bd",
    "filtered": "#8c564b",
    "sliding": "#e377c2",
    "bandpass": "#17becf",
}
#: Colours of the other labels (tunings ``ndob:beta=5``, ``momentum@dynamic``, duals
#: ``FAST+SLOW``): none of :data:`BASE_COLORS`, nor black (the ground truth) or light grey
#: (the contacts).
VARIANT_COLORS: tuple[str, ...] = (
    "#d62728",
    "#bcbd22",
    "#6a3d9a",
    "#008080",
    "#e6ab02",
    "#c51b7d",
    "#006d2c",
    "#a63603",
    "#000080",
    "#fb9a99",
    "#800000",
    "#4d4d4d",
    "#b2df8a",
)
#: Opacity of a detected event's shading (and of its legend patch).
EVENT_ALPHA = 0.12
#: Font size of the link / force notes of the events.
NOTE_FONTSIZE = 7.5


def _variant_index(label: str) -> int:
    """A stable index into :data:`VARIANT_COLORS` (the same in every process and run)."""
    return zlib.crc32(f"ursafe{label}".encode()) % len(VARIANT_COLORS)


def detector_color(label: str) -> str:
    """The colour of detector ``label`` in every figure (a hex string).

    An observer's default label (``ndob``, ``momentum``, ...) and the baseline ``ur`` have
    a fixed colour (:data:`BASE_COLORS`); any other label (a tuning, a threshold kind, a
    dual) one of :data:`VARIANT_COLORS` chosen by a stable hash of the label, so it does
    not depend on which other detectors a figure shows or in what order.
    """
    label = str(label).strip()
    if label in BASE_COLORS:
        return BASE_COLORS[label]
    return VARIANT_COLORS[_variant_index(label)]


def detector_colors(labels: Iterable[str]) -> dict[str, str]:
    """label -> colour for the detectors of one figure: :func:`detector_color` of each.

    Two labels of the figure whose hashes pick the same variant colour are told apart:
    the one with fewer members (a single detector before a dual), then the shorter, then
    the alphabetically first keeps its colour, the other takes the next free variant
    colour. Observers' default labels and ``ur`` always keep theirs.
    """
    labs = list(dict.fromkeys(str(x) for x in labels))
    out = {lab: BASE_COLORS[lab.strip()] for lab in labs if lab.strip() in BASE_COLORS}
    used = set(out.values())
    rest = sorted((lab for lab in labs if lab not in out),
                  key=lambda lab: (lab.count("+"), len(lab), lab))  # fmt: skip
    for lab in rest:
        k = _variant_index(lab.strip())
        for step in range(len(VARIANT_COLORS)):
            c = VARIANT_COLORS[(k + step) % len(VARIANT_COLORS)]
            if c not in used:
                break
        else:  # more labels than colours: share the hashed one
            c = VARIANT_COLORS[k]
        out[lab] = c
        used.add(c)
    return {lab: out[lab] for lab in labs}


def zoom_window(
    t: np.ndarray,
    collisions: Sequence[tuple[float, float]] | None = None,
    events: Sequence[Any] | None = None,
    before: float = 0.25,
    after: float = 0.6,
    ratio: float = 2.5,
) -> tuple[float, float] | None:
    """The time range worth a zoom: around the first contact, else the first detection.

    Returns ``None`` when there is nothing to zoom on, or when the window is already
    short (less than ``ratio`` times the zoom).

    Parameters
    ----------
    t : (N,) time [s].
    collisions : ground-truth ``(t_on, t_off)`` intervals.
    events : detection events (``t_start``, ``t_end``).
    before, after : seconds shown before the start and after the end of the event.
    ratio : smallest full-window / zoom ratio for which a zoom is drawn.
    """
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        return None
    span = float(t[-1] - t[0])
    inside = [c for c in collisions or [] if t[0] <= c[0] <= t[-1]]
    if inside:
        on, off = min(inside)
    else:
        evs = [e for e in events or [] if t[0] <= e.t_start <= t[-1]]
        if not evs:
            return None
        first = min(evs, key=lambda e: e.t_start)
        on, off = first.t_start, max(first.t_start, getattr(first, "t_end", first.t_start))
    lo, hi = max(float(t[0]), on - before), min(float(t[-1]), off + after)
    if hi - lo <= 0 or span < ratio * (hi - lo):
        return None
    return lo, hi


def _roughness(x: np.ndarray) -> float:
    """Noise level of a trace: the standard deviation of its sample-to-sample change."""
    d = np.diff(np.asarray(x, dtype=float))
    return float(np.std(d)) if d.size else 0.0


def plot_estimates(
    path: str | os.PathLike[str],
    t: np.ndarray,
    estimates: Mapping[str, np.ndarray],
    thresholds: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    events: Sequence[Any] | None = None,
    joints: Sequence[int] | None = None,
    collisions: Sequence[tuple[float, float]] | None = None,
    tau_ext: np.ndarray | None = None,
    title: str | None = None,
    time_origin: float | None = None,
    zoom: tuple[float, float] | str | None = "auto",
    notes: Sequence[tuple[float, str]] = (),
) -> None:
    """Write :func:`estimates_figure` to ``path`` (PNG, PDF, SVG, ... by suffix), atomically."""
    fig = estimates_figure(
        t,
        estimates,
        thresholds=thresholds,
        events=events,
        joints=joints,
        collisions=collisions,
        tau_ext=tau_ext,
        title=title,
        time_origin=time_origin,
        zoom=zoom,
        notes=notes,
    )
    suffix = os.path.splitext(os.fspath(path))[1] or ".png"
    with atomic_path(path, suffix=suffix) as tmp:
        fig.savefig(tmp, dpi=120, format=suffix.lstrip("."))


def estimates_figure(
    t: np.ndarray,
    estimates: Mapping[str, np.ndarray],
    thresholds: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    events: Sequence[Any] | None = None,
    joints: Sequence[int] | None = None,
    collisions: Sequence[tuple[float, float]] | None = None,
    tau_ext: np.ndarray | None = None,
    title: str | None = None,
    time_origin: float | None = None,
    zoom: tuple[float, float] | str | None = "auto",
    notes: Sequence[tuple[float, str]] = (),
) -> Any:
    """A figure of disturbance estimates, one panel per joint (a matplotlib ``Figure``
    with an Agg canvas, outside pyplot: nothing to close).

    Every detector has its colour of :func:`detector_colors` (the same in every figure);
    the legend's patches are those of the shading.

    Parameters
    ----------
    t : (N,) time [s].
    estimates : label -> (N, n) estimates of the disturbance torque (Eq. 13) [N m].
    thresholds : label -> (lower, upper), drawn dashed in the label's colour; (n,)
        static or (N, n) time-varying bounds.
    events : objects with ``t_start``, ``joints`` and ``observer`` (e.g.
        :class:`~ursafe.detection.events.Event`): a dotted vertical line at each
        detection on the crossing joints' panels, in the observer's colour; without
        ground truth, each event's interval is shaded lightly.
    joints : 1-based joints to show (default: all).
    collisions : ground-truth ``(t_on, t_off)`` intervals, shaded grey.
    tau_ext : (N, n) ground-truth external torque, drawn in black over the estimates.
    title : figure title.
    time_origin : subtracted from every time on the axis (default ``t[0]``).
    zoom : ``(t0, t1)`` for a zoomed column beside the full view, ``"auto"`` (default:
        :func:`zoom_window`, a zoom only when the event is short against the window)
        or ``None`` (no zoom).
    notes : ``(time, text)`` written at the top of the first panel (e.g. the isolated
        link and estimated force of each event).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fr = _frame(t, estimates, thresholds, events, joints, collisions, tau_ext, time_origin, zoom)
    ncol = 2 if fr.win is not None else 1
    fig = Figure(figsize=(8.0 + 3.5 * (ncol - 1), 1.9 * len(fr.joints) + 1.3))
    FigureCanvasAgg(fig)
    axes = fig.subplots(
        len(fr.joints),
        ncol,
        sharex="col",
        squeeze=False,
        gridspec_kw={"width_ratios": [2.2, 1.0]} if ncol == 2 else None,
    )
    for row, j in enumerate(fr.joints):
        # per panel, roughest trace first, so a smoother one stays visible on top of it
        order = sorted(estimates, key=lambda lab: -_roughness(np.asarray(estimates[lab])[:, j - 1]))
        lw = {lab: 1.4 - 0.6 * k / max(1, len(order) - 1) for k, lab in enumerate(order)}
        for col in range(ncol):
            _draw_panel(axes[row, col], fr, j, order, lw)
            if col == 1 and fr.win is not None:  # the zoom column (ncol == 2: win is set)
                _zoom_panel(axes[row, col], fr, j, order)
            else:
                _full_panel(axes[row, col], fr, j)
    _lay_out(fig, axes, _legend_handles(fr), fr, title)
    if notes:  # the isolated link and force of each event, once the layout is final
        _place_notes(fig, axes[0, 0], [(tn - fr.t0, text) for tn, text in notes])
    return fig


@dataclass
class _Frame:
    """What every panel of :func:`estimates_figure` draws from: its inputs (checked,
    ``joints`` 1-based), the time origin ``t0`` and the times from it ``tt``, every
    detector's colour, the zoom window (None: no zoom column) and the samples away
    from the contacts (``quiet``)."""

    t: np.ndarray
    estimates: Mapping[str, np.ndarray]
    thresholds: Mapping[str, tuple[np.ndarray, np.ndarray]]
    events: Sequence[Any]
    joints: list[int]
    collisions: Sequence[tuple[float, float]]
    tau_ext: np.ndarray | None
    t0: float
    tt: np.ndarray
    colors: dict[str, str]
    win: tuple[float, float] | None
    quiet: np.ndarray


def _frame(
    t: np.ndarray,
    estimates: Mapping[str, np.ndarray],
    thresholds: Mapping[str, tuple[np.ndarray, np.ndarray]] | None,
    events: Sequence[Any] | None,
    joints: Sequence[int] | None,
    collisions: Sequence[tuple[float, float]] | None,
    tau_ext: np.ndarray | None,
    time_origin: float | None,
    zoom: tuple[float, float] | str | None,
) -> _Frame:
    """The checked inputs of :func:`estimates_figure`, its colours and its zoom window.

    Raises
    ------
    InputError
        No estimates, a joint out of range, or a bad ``zoom``.
    """
    if not estimates:
        raise InputError("plot: no estimates to draw")
    t = np.asarray(t, dtype=float)
    n = next(iter(estimates.values())).shape[1]
    joints = list(joints) if joints else list(range(1, n + 1))
    if any(not 1 <= j <= n for j in joints):
        raise InputError(f"plot: joints must be in 1..{n}, got {joints}")
    t0 = float(t[0]) if time_origin is None else float(time_origin)
    colors = detector_colors(
        [*estimates, *(thresholds or {}), *(str(e.observer) for e in events or [])]
    )
    win = zoom_window(t, collisions, events) if zoom == "auto" else zoom
    if win is not None and not isinstance(win, tuple | list):
        raise InputError(f"plot: zoom must be (t0, t1), 'auto' or None, got {zoom!r}")
    quiet = np.ones(t.size, bool)  # away from the contacts (and the estimates' decay after)
    for on, off in collisions or []:
        quiet &= (t < on) | (t > off + SETTLE)
    return _Frame(
        t, estimates, thresholds or {}, events or [], joints, collisions or [], tau_ext, t0,
        t - t0, colors, win, quiet,
    )  # fmt: skip


def _draw_panel(ax: Axes, fr: _Frame, j: int, order: list[str], lw: dict[str, float]) -> None:
    """Joint ``j``'s panel (full or zoomed): the contacts or events shaded, the
    estimates (in ``order``, widths ``lw``), the external torque, the thresholds
    (dashed) and the detection instants (dotted)."""
    t0, tt, colors = fr.t0, fr.tt, fr.colors
    for on, off in fr.collisions:
        ax.axvspan(on - t0, off - t0, color="0.82", lw=0, zorder=0)
    if not fr.collisions:
        for e in fr.events:
            if j in e.joints:
                t_end = getattr(e, "t_end", e.t_start)
                ax.axvspan(e.t_start - t0, max(t_end, e.t_start + 0.02) - t0,
                           facecolor=colors[str(e.observer)], alpha=EVENT_ALPHA, lw=0,
                           zorder=0)  # fmt: skip
    for k, lab in enumerate(order):
        ax.plot(tt, np.asarray(fr.estimates[lab])[:, j - 1], color=colors[lab],
                lw=lw[lab], alpha=0.9, zorder=2 + k)  # fmt: skip
    if fr.tau_ext is not None:
        ax.plot(tt, np.asarray(fr.tau_ext)[:, j - 1], color="k", lw=1.1, zorder=3 + len(order))
    for lab, (lo, hi) in fr.thresholds.items():
        c = colors.get(lab, "0.4")
        for b in (np.asarray(lo), np.asarray(hi)):
            if b.ndim == 2:  # time-varying bounds (N, n)
                ax.plot(tt, b[:, j - 1], color=c, ls="--", lw=0.9, zorder=1)
            else:
                ax.axhline(float(b[j - 1]), color=c, ls="--", lw=0.9, zorder=1)
    for e in fr.events:
        if j in e.joints:
            tj = (e.joint_t_start.get(j, e.t_start) if hasattr(e, "joint_t_start")
                  else e.t_start)  # fmt: skip
            ax.axvline(tj - t0, color=colors[str(e.observer)], ls=":", lw=1.3,
                       zorder=20)  # fmt: skip
    ax.grid(True, lw=0.3)


def _ylabel(j: int) -> str:
    return f"$\\hat\\tau_{{d,{j}}}$ [N m]"


def _zoom_panel(ax: Axes, fr: _Frame, j: int, order: list[str]) -> None:
    """The zoom column's panel of joint ``j``: its window and the traces' range in it."""
    assert fr.win is not None
    win, t = fr.win, fr.t
    ax.set_ylabel(_ylabel(j), fontsize=8)
    sel = (t >= win[0]) & (t <= win[1])
    ax.set_xlim(win[0] - fr.t0, win[1] - fr.t0)
    ys = [np.asarray(fr.estimates[lab])[sel, j - 1] for lab in order]
    if fr.tau_ext is not None:
        ys.append(np.asarray(fr.tau_ext)[sel, j - 1])
    ys = [y[np.isfinite(y)] for y in ys if y.size]
    if ys and any(y.size for y in ys):
        lo_y = min(float(y.min()) for y in ys if y.size)
        hi_y = max(float(y.max()) for y in ys if y.size)
        pad = 0.08 * (hi_y - lo_y) + 1e-9
        ax.set_ylim(lo_y - pad, hi_y + pad)


def _full_panel(ax: Axes, fr: _Frame, j: int) -> None:
    """The full view's panel of joint ``j``: beside it each estimate's largest size
    away from the contacts (with several estimates), and the zoomed range framed."""
    from matplotlib.lines import Line2D

    estimates, colors, win, quiet = fr.estimates, fr.colors, fr.win, fr.quiet
    ax.set_ylabel(_ylabel(j))
    if len(estimates) > 1 and quiet.any():  # the bands differ: say by how much
        peak = {
            lab: float(np.nanmax(np.abs(np.asarray(v)[quiet, j - 1])))
            for lab, v in estimates.items()
        }
        band = [
            Line2D([], [], color=colors[lab], lw=1.3, label=f"±{peak[lab]:.2g}")
            for lab in estimates
        ]
        ax.legend(handles=band, loc="center left", bbox_to_anchor=(1.0, 0.5),
                  fontsize=6.5, frameon=False, handlelength=1.2,
                  title="max |est|\naway from\ncontact" if fr.collisions else "max |est|",
                  title_fontsize=6.5)  # fmt: skip
    if win is not None:
        ax.axvspan(win[0] - fr.t0, win[1] - fr.t0, facecolor="none", edgecolor="0.7",
                   ls="-", lw=0.6, zorder=0)  # fmt: skip


def _legend_handles(fr: _Frame) -> list[Artist]:
    """The figure legend's entries: every detector's colour, then what the dashed,
    dotted and shaded marks mean."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    estimates, colors, thresholds, events = fr.estimates, fr.colors, fr.thresholds, fr.events
    handles: list[Artist] = [
        Line2D([], [], color=colors[lab], lw=1.3, label=lab) for lab in estimates
    ]
    # detectors with thresholds or events but no trace drawn: their colour named too
    handles += [
        Line2D(
            [],
            [],
            color=colors[lab],
            ls="--" if lab in thresholds else ":",
            lw=1.3,
            label=f"{lab} (no estimate drawn)",
        )
        for lab in colors
        if lab not in estimates
    ]
    if fr.tau_ext is not None:
        handles.append(Line2D([], [], color="k", lw=1.1, label="$\\tau_{ext}$ (ground truth)"))
    if thresholds:
        handles.append(Line2D([], [], color="0.3", ls="--", lw=0.9,
                              label="threshold (dashed, detector's colour)"))  # fmt: skip
    if events:
        handles.append(Line2D([], [], color="0.3", ls=":", lw=1.3,
                              label="detection instant (dotted, detector's colour)"))  # fmt: skip
    if fr.collisions:
        handles.append(Patch(facecolor="0.82", lw=0, label="contact (ground truth)"))
    elif events:  # one patch per detector, as its events are shaded
        for lab in dict.fromkeys(str(e.observer) for e in events):
            handles.append(Patch(facecolor=colors[lab], alpha=EVENT_ALPHA, lw=0,
                                 label=f"{lab}: detected event"))  # fmt: skip
    if fr.win is not None:
        handles.append(Patch(facecolor="none", edgecolor="0.7", lw=0.6, label="zoomed range"))
    return handles


def _lay_out(
    fig: Figure, axes: np.ndarray, handles: list[Artist], fr: _Frame, title: str | None
) -> None:
    """The axis labels, the zoom's title, the figure title and legend above the panels,
    and the layout around them."""
    t0, win = fr.t0, fr.win
    xlabel = f"time [s] (from {t0:.3f} s)"
    axes[-1, 0].set_xlabel(xlabel)
    if win is not None:  # ncol == 2
        axes[0, 1].set_title(f"zoom: {win[0] - t0:.2f} .. {win[1] - t0:.2f} s", fontsize=9)
        axes[-1, 1].set_xlabel(xlabel)
    height = fig.get_figheight()
    if title:
        import textwrap

        title = "\n".join(textwrap.wrap(title, int(9 * fig.get_figwidth())))
    title_in = 0.1 + 0.25 * title.count("\n") + 0.25 if title else 0.05
    longest = max(len(str(h.get_label())) for h in handles)
    ncol_leg = max(1, min(len(handles), 5, int(fig.get_figwidth() * 13 / (longest + 6))))
    rows = -(-len(handles) // ncol_leg)
    fig.legend(handles=handles, loc="upper center", ncol=ncol_leg, fontsize=7.5,
               frameon=False, bbox_to_anchor=(0.5, 1.0 - title_in / height))  # fmt: skip
    if title:
        fig.suptitle(title, y=1.0 - 0.06 / height, va="top")
    fig.tight_layout()
    fig.subplots_adjust(top=1.0 - (title_in + 0.2 * rows + 0.12) / height)


def _place_notes(fig: Any, ax: Any, notes: Sequence[tuple[float, str]]) -> None:
    """Write each ``(time, text)`` note horizontally at the top of ``ax``, none over another.

    A note goes on the highest line where it does not overlap a note already placed
    (measured with the renderer); notes that fit on no line of the panel's upper half
    are left out and counted in a last note at the bottom right.
    """
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    box = ax.get_window_extent(renderer)
    x0, x1 = ax.get_xlim()
    pad = 0.06 * fig.dpi  # px between two notes
    lines: list[list[tuple[float, float]]] = []
    height = 0.0
    left_out = 0
    for tn, text in sorted(notes, key=lambda n: n[0]):
        if not x0 <= tn <= x1:
            continue
        art = ax.text(tn, 1.0, text, transform=ax.get_xaxis_transform(), fontsize=NOTE_FONTSIZE,
                      ha="left", va="top", zorder=30, clip_on=False,
                      bbox={"boxstyle": "square,pad=0.1", "facecolor": "white", "alpha": 0.8,
                            "edgecolor": "none"})  # fmt: skip
        ext = art.get_window_extent(renderer)
        w, h = ext.width, ext.height + pad
        height = max(height, h)
        xs = ext.x0
        if ext.x1 > box.x1:  # at the right edge: end the note at its time instead
            art.set_ha("right")
            xs = ext.x0 - w
        span = (xs - pad, xs + w + pad)
        k = next(
            i
            for i, taken in enumerate([*lines, []])
            if all(span[1] <= a or span[0] >= b for a, b in taken)
        )
        if (k + 1) * h > 0.5 * box.height:
            art.remove()
            left_out += 1
            continue
        if k == len(lines):
            lines.append([])
        lines[k].append(span)
        art.set_y(1.0 - k * h / box.height)
    if left_out:
        ax.text(1.0, 0.0, f"+{left_out} more event notes (see the report)",
                transform=ax.transAxes, fontsize=NOTE_FONTSIZE, ha="right", va="bottom",
                zorder=30, bbox={"boxstyle": "square,pad=0.1", "facecolor": "white",
                                 "alpha": 0.8, "edgecolor": "none"})  # fmt: skip
