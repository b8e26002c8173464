"""Monte Carlo detection statistics on the simulated UR10e (``ursafe evaluate``).

What no single replay shows: how often each detector configuration detects a
collision, how fast, as a function of the force, and how often it fires without
one. A campaign draws ``collisions`` random collisions and simulates them on the
committed task trajectories (``trajectories/*.json``).

Design
------
1. **Thresholds.** Each trajectory is simulated ``free_runs`` times without
   collision (own noise seeds); every detector's thresholds come from those runs,
   per trajectory (``thresholds = "task"``, the paper's task-specific bounds) or from
   all of them together (``"global"``).
2. **False positives.** Each trajectory is simulated ``check_runs`` more times
   without collision (fresh noise seeds): every event there is a false positive.
3. **Collisions.** Runs of one trajectory period (``periods``) carry several
   collisions, one per *slot*: slot ``k`` covers ``[start + k slot, start + (k+1)
   slot)`` and its collision starts at a uniform time such that contact,
   ``tolerance`` and ``recovery`` fit in the slot, so collisions never overlap and
   each observer is back in its band before the next one. Runs cycle through the
   trajectories until ``collisions`` are placed; each run has its own noise seed.
   The collision-free stretches of these runs also count for the false-positive
   rate: an event starting outside every ``[t_on, t_off + tolerance + recovery]``
   is a false positive; one starting in ``(t_off + tolerance, t_off + tolerance +
   recovery]`` is a *late* event (the observer's reaction to the end of the
   contact, e.g. the band-pass undershoot), counted separately and excluded,
   with that window, from the collision-free time.

Each collision (drawn in this order from ``numpy.random.default_rng(seed)``): kind
``hard`` with probability ``hard_fraction``; peak force log-uniform in
``hard_force`` / ``soft_force`` [N]; duration uniform in ``hard_duration`` /
``soft_duration`` [s]; start time in its slot; link uniform in ``links`` (7 =
tool0); point of application uniformly along the link (from its frame's origin to
the next joint) plus a uniform offset of up to ``point_spread`` [m] per axis;
direction uniform on the sphere; soft pushes ramp over a uniform 1/4 to 1/2 of
their duration. Ground truth: the simulator's ``collision`` labels and
``tau_ext``. A detector detects a collision if one of its events starts in
``[t_on, t_off + tolerance]`` (:func:`~ursafe.detection.events.evaluate`); the
delay is from ``t_on`` (contact start) to the causal detection instant
(``min_samples`` debounce included).

The same seed gives the same collisions, noise, events and numbers (timings
aside).

Detector configurations are spec strings (``momentum``, ``ndob:beta=5``,
``bandpass``, ``momentum@dynamic``, ``ur``) plus dual detectors ``FAST,SLOW``
(:func:`~ursafe.detection.pipeline.parse_dual`), reported as ``FAST+SLOW``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.progress import eta

__all__ = [
    "CAMPAIGN_SCHEMA",
    "CampaignResult",
    "CampaignSettings",
    "plan_campaign",
    "run_campaign",
    "write_campaign",
]

CAMPAIGN_SCHEMA = "ursafe-campaign/1"

DEFAULT_DETECTORS = (
    "momentum",
    "ndob",
    "ndob:beta=5",
    "filtered",
    "bandpass",
    "momentum@dynamic",
    "ur",
)
DEFAULT_DUAL = ("ndob,ndob:beta=5", "bandpass,ndob:beta=5")


def _pair(value: Any, name: str, positive: bool = True) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(f"[evaluate] {name}: expected [min, max], got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi and (lo > 0 or not positive)):
        raise InputError(f"[evaluate] {name}: expected 0 < min <= max, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class CampaignSettings:
    """Settings of a campaign (config ``[evaluate]``; see the module docstring).

    Attributes
    ----------
    collisions : number of collisions. seed : seed of everything random.
    trajectories : trajectory files (names in ``trajectories/`` or paths);
        empty = every committed ``trajectories/*.json``.
    periods : run length in trajectory periods.
    hard_fraction : probability of a hard collision.
    hard_force, soft_force : peak force ranges [N] (log-uniform).
    hard_duration, soft_duration : contact duration ranges [s] (uniform).
    links : links a force may act on (1..6, 7 = tool0).
    point_spread : offset of the point of application [m] per axis.
    start : first slot start [s] (after the detection warm-up).
    slot : slot length [s]. recovery : post-contact window for late events [s].
    free_runs, check_runs : collision-free runs per trajectory for thresholds and for
        false positives.
    thresholds : ``"task"`` (per trajectory) or ``"global"``.
    force_bins : bins of the curves against force (log-spaced over each range).
    detectors : detector specs. dual : ``FAST,SLOW`` pairs.
    false_alarm_rate : ``""`` (the margin rule) or a rate such as ``"1/h"``: thresholds
        for that false-alarm rate per detector
        (:mod:`ursafe.detection.false_alarm`; needs ``free_runs >= 10`` one-period
        blocks, or ``block`` [s] to cut the runs).
    """

    collisions: int = 200
    seed: int = 0
    trajectories: tuple[str, ...] = ()
    periods: int = 1
    hard_fraction: float = 0.5
    hard_force: tuple[float, float] = (20.0, 300.0)
    soft_force: tuple[float, float] = (10.0, 120.0)
    hard_duration: tuple[float, float] = (0.01, 0.05)
    soft_duration: tuple[float, float] = (0.5, 2.5)
    links: tuple[int, ...] = (2, 3, 4, 5, 6, 7)
    point_spread: float = 0.05
    start: float = 2.0
    slot: float = 6.0
    recovery: float = 2.5
    free_runs: int = 3
    check_runs: int = 1
    thresholds: str = "task"
    force_bins: int = 6
    detectors: tuple[str, ...] = DEFAULT_DETECTORS
    dual: tuple[str, ...] = DEFAULT_DUAL
    false_alarm_rate: str = ""
    block: float = 0.0

    def __post_init__(self) -> None:
        w = "[evaluate]"
        if str(self.false_alarm_rate).strip():
            from ursafe.detection.false_alarm import parse_rate

            parse_rate(self.false_alarm_rate)
        if not (math.isfinite(float(self.block)) and float(self.block) >= 0):
            raise InputError(f"{w} block must be >= 0 s, got {self.block!r}")
        if not (isinstance(self.collisions, int) and self.collisions >= 1):
            raise InputError(f"{w} collisions must be an integer >= 1, got {self.collisions!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"{w} seed must be an integer >= 0, got {self.seed!r}")
        if not (isinstance(self.periods, int) and self.periods >= 1):
            raise InputError(f"{w} periods must be an integer >= 1, got {self.periods!r}")
        if not 0 <= float(self.hard_fraction) <= 1:
            raise InputError(f"{w} hard_fraction must be in [0, 1], got {self.hard_fraction!r}")
        for name in ("hard_force", "soft_force", "hard_duration", "soft_duration"):
            object.__setattr__(self, name, _pair(getattr(self, name), name))
        try:
            links = tuple(int(v) for v in self.links)
        except (TypeError, ValueError):
            raise InputError(f"{w} links: expected a list of 1..7, got {self.links!r}") from None
        if not links or any(not 1 <= v <= 7 for v in links):
            raise InputError(f"{w} links: expected a non-empty list of 1..7, got {self.links!r}")
        object.__setattr__(self, "links", links)
        for name in ("point_spread", "start", "recovery"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"{w} {name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("free_runs", "check_runs"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= (1 if name == "free_runs" else 0)):
                raise InputError(f"{w} {name} must be an integer >= 1 (check_runs >= 0), got {v!r}")
        if self.thresholds not in ("task", "global"):
            raise InputError(f"{w} thresholds must be 'task' or 'global', got {self.thresholds!r}")
        if not (isinstance(self.force_bins, int) and self.force_bins >= 1):
            raise InputError(f"{w} force_bins must be an integer >= 1, got {self.force_bins!r}")
        object.__setattr__(self, "trajectories", tuple(str(t) for t in self.trajectories))
        object.__setattr__(self, "detectors", tuple(str(d) for d in self.detectors))
        object.__setattr__(self, "dual", tuple(str(d) for d in self.dual))
        if not self.detectors and not self.dual:
            raise InputError(f"{w} no detector given")

    def check_slot(self, tolerance: float) -> None:
        """The slot must hold the longest contact, the tolerance and the recovery."""
        need = max(self.hard_duration[1], self.soft_duration[1]) + tolerance + self.recovery
        if self.slot <= need:
            raise InputError(
                f"[evaluate] slot = {self.slot:g} s is too short: the longest contact "
                f"({max(self.hard_duration[1], self.soft_duration[1]):g} s) + tolerance "
                f"({tolerance:g} s) + recovery ({self.recovery:g} s) need more than {need:g} s"
            )

    @classmethod
    def from_config(cls, section: dict[str, Any], **overrides: Any) -> CampaignSettings:
        """Settings from ``[evaluate]``; ``overrides`` that are not None win."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(section) - known)
        if unknown:
            raise InputError(
                f"[evaluate]: unknown key(s) {', '.join(unknown)} "
                f"(known: {', '.join(sorted(known))})"
            )
        values = {**section, **{k: v for k, v in overrides.items() if v is not None}}
        for key in ("trajectories", "detectors", "dual", "links"):
            if key in values:
                v = values[key]
                if isinstance(v, str) or not isinstance(v, Sequence):
                    raise InputError(f"[evaluate] {key}: expected a list, got {v!r}")
                values[key] = tuple(v)
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        return {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()
        }


# --------------------------------------------------------------------------- the plan


@dataclass
class PlannedRun:
    """One simulated run of the campaign."""

    name: str
    role: str  # "free" (thresholds), "check" (false positives) or "collision"
    trajectory: str
    seed: int
    duration: float
    collisions: list[int] = field(default_factory=list)  # indices into the plan


def _trajectory_files(settings: CampaignSettings) -> list[Path]:
    from ursafe.config import TRAJECTORY_DIR

    if not settings.trajectories:
        files = sorted(TRAJECTORY_DIR.glob("*.json"))
        if not files:
            raise InputError(f"no trajectory in {TRAJECTORY_DIR}")
        return files
    out = []
    for name in settings.trajectories:
        p = Path(name).expanduser()
        if not p.is_file() and (TRAJECTORY_DIR / name).is_file():
            p = TRAJECTORY_DIR / name
        if not p.is_file():
            raise InputError(f"[evaluate] trajectory {name!r} not found (nor in {TRAJECTORY_DIR})")
        out.append(p)
    return out


def _link_segment(robot: Any, link: int) -> np.ndarray:
    """From link ``link``'s frame origin to the next joint (its frame), [m]."""
    n = robot.n
    if link < n:
        return np.asarray(robot.chain.joints[link].p, dtype=float)
    if link == n:
        return np.asarray(robot.chain.tool_p, dtype=float)
    return np.zeros(3)


def plan_campaign(
    settings: CampaignSettings,
    periods: dict[str, float],
    robot: Any,
    tolerance: float,
) -> tuple[list[PlannedRun], list[Any]]:
    """The runs and the collisions of a campaign (deterministic for ``settings.seed``).

    Parameters
    ----------
    settings : the campaign. periods : trajectory name -> period [s] (in order).
    robot : the kinematic model (link geometry). tolerance : detection tolerance [s].

    Returns
    -------
    runs, collisions : :class:`PlannedRun` list and the
        :class:`~ursafe.experiment.collisions.Collision` of every index.
    """
    from ursafe.experiment.collisions import make_collision

    settings.check_slot(tolerance)
    rng = np.random.default_rng(settings.seed)
    names = list(periods)
    runs: list[PlannedRun] = []
    for role, count in (("free", settings.free_runs), ("check", settings.check_runs)):
        for name in names:
            for k in range(count):
                runs.append(
                    PlannedRun(
                        f"{role}-{Path(name).stem}-{k + 1}",
                        role,
                        name,
                        int(rng.integers(1, 2**31 - 1)),
                        settings.periods * periods[name],
                    )
                )
    slots = {
        n: int(math.floor((settings.periods * periods[n] - settings.start) / settings.slot))
        for n in names
    }
    usable = [n for n in names if slots[n] > 0]
    if not usable:
        raise InputError(
            f"[evaluate] no trajectory is long enough for one slot of {settings.slot:g} s "
            f"after start = {settings.start:g} s (periods: {periods})"
        )
    collisions: list[Any] = []
    r = 0
    while len(collisions) < settings.collisions:
        name = usable[r % len(usable)]
        duration = settings.periods * periods[name]
        run = PlannedRun(
            f"collision-{r + 1:03d}-{Path(name).stem}",
            "collision",
            name,
            int(rng.integers(1, 2**31 - 1)),
            duration,
        )
        for k in range(min(slots[name], settings.collisions - len(collisions))):
            hard = bool(rng.random() < settings.hard_fraction)
            kind = "hard" if hard else "soft"
            f_lo, f_hi = settings.hard_force if hard else settings.soft_force
            d_lo, d_hi = settings.hard_duration if hard else settings.soft_duration
            force = float(np.exp(rng.uniform(np.log(f_lo), np.log(f_hi))))
            dur = float(rng.uniform(d_lo, d_hi))
            s0 = settings.start + k * settings.slot
            latest = s0 + settings.slot - dur - tolerance - settings.recovery
            t_on = float(rng.uniform(s0, latest))
            link = int(settings.links[int(rng.integers(len(settings.links)))])
            frac = float(rng.random())
            offset = rng.uniform(-1.0, 1.0, 3) * settings.point_spread
            point = frac * _link_segment(robot, link) + offset
            d = rng.standard_normal(3)
            d /= np.linalg.norm(d)
            rise = float(rng.uniform(0.25, 0.5)) * dur
            collisions.append(
                make_collision(
                    kind,
                    round(t_on, 6),
                    link,
                    round(force, 3),
                    round(dur, 6),
                    tuple(np.round(d, 6)),
                    tuple(np.round(point, 6)),
                    round(rise, 6) if not hard else None,
                )
            )
            run.collisions.append(len(collisions) - 1)
        runs.append(run)
        r += 1
    return runs, collisions


# --------------------------------------------------------------------------- results


@dataclass
class CampaignResult:
    """Outcome of :func:`run_campaign`.

    Attributes
    ----------
    settings : the campaign settings. detection : the ``[detection]`` values used.
    labels : detector configurations (single detectors, then duals ``FAST+SLOW``).
    runs : the planned runs (dicts). collisions : one row per collision: its
        parameters, ``peak_tau_ext`` and ``delay`` (label -> s or None).
    false_positives : label -> ``{"free_run_events", "collision_run_events",
        "late_events", "hours", "per_hour"}``.
    stats : label -> summary (rates, delays, curves against force).
    timings : wall times [s].
    """

    settings: CampaignSettings
    detection: dict[str, Any]
    labels: list[str]
    runs: list[dict[str, Any]]
    collisions: list[dict[str, Any]]
    false_positives: dict[str, dict[str, Any]]
    stats: dict[str, dict[str, Any]]
    timings: dict[str, float]
    model: str = ""
    thresholds_files: list[str] = field(default_factory=list)
    false_alarm: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": CAMPAIGN_SCHEMA,
            "model": self.model,
            "settings": self.settings.to_dict(),
            "detection": self.detection,
            "labels": self.labels,
            "stats": self.stats,
            "false_positives": self.false_positives,
            "collisions": self.collisions,
            "runs": self.runs,
            "thresholds_files": self.thresholds_files,
            "false_alarm": self.false_alarm,
            "timings": self.timings,
        }

    def table(self) -> list[dict[str, Any]]:
        """One row per detector configuration (the report's table)."""
        rows = []
        for lab in self.labels:
            s = self.stats[lab]
            fp = self.false_positives[lab]
            rows.append(
                {
                    "detector": lab,
                    "detected": f"{s['all']['detected']}/{s['all']['n']}",
                    "hard_rate": s["hard"]["rate"],
                    "soft_rate": s["soft"]["rate"],
                    "hard_delay_median_ms": s["hard"]["delay_median_ms"],
                    "hard_delay_mean_ms": s["hard"]["delay_mean_ms"],
                    "soft_delay_median_ms": s["soft"]["delay_median_ms"],
                    "soft_delay_mean_ms": s["soft"]["delay_mean_ms"],
                    "fp": fp["free_run_events"] + fp["collision_run_events"],
                    "fp_per_hour": fp["per_hour"],
                    "late": fp["late_events"],
                    "min_detected_force_hard": s["hard"].get("min_detected_force"),
                    "min_detected_force_soft": s["soft"].get("min_detected_force"),
                    "isolation_rate": s.get("identification", {}).get("isolation_rate"),
                    "soft_force_ratio_median": s.get("identification", {})
                    .get("force_soft", {})
                    .get("ratio_median"),
                }
            )
        return rows


def _ms(x: float | None) -> float | None:
    return None if x is None else round(1000.0 * x, 2)


def _delay_stats(delays: list[float]) -> dict[str, Any]:
    if not delays:
        return {"delay_mean_ms": None, "delay_median_ms": None, "delay_p90_ms": None,
                "delay_max_ms": None}  # fmt: skip
    d = np.asarray(delays)
    return {
        "delay_mean_ms": _ms(float(d.mean())),
        "delay_median_ms": _ms(float(np.median(d))),
        "delay_p90_ms": _ms(float(np.quantile(d, 0.9))),
        "delay_max_ms": _ms(float(d.max())),
    }


def _stats(
    rows: list[dict[str, Any]], label: str, settings: CampaignSettings
) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for kind in ("all", "hard", "soft"):
        sel = [r for r in rows if kind == "all" or r["kind"] == kind]
        delays = [r["delay"][label] for r in sel if r["delay"][label] is not None]
        n = len(sel)
        forces = [r["force"] for r in sel if r["delay"][label] is not None]
        entry: dict[str, Any] = {
            "n": n,
            "detected": len(delays),
            "min_detected_force": round(float(min(forces)), 3) if forces else None,
            "missed": n - len(delays),
            "rate": round(len(delays) / n, 4) if n else None,
            **_delay_stats(delays),
        }
        if kind != "all":
            lo, hi = settings.hard_force if kind == "hard" else settings.soft_force
            edges = np.geomspace(lo, hi, settings.force_bins + 1) if hi > lo else np.array([lo, hi])
            curve = []
            for a, b in zip(edges[:-1], edges[1:], strict=True):
                last = b == edges[-1]
                inb = [r for r in sel if a <= r["force"] < b or (last and r["force"] == b)]
                dl = [r["delay"][label] for r in inb if r["delay"][label] is not None]
                curve.append(
                    {
                        "force_lo": round(float(a), 3),
                        "force_hi": round(float(b), 3),
                        "force_center": round(float(np.sqrt(a * b)), 3),
                        "n": len(inb),
                        "detected": len(dl),
                        "rate": round(len(dl) / len(inb), 4) if inb else None,
                        **_delay_stats(dl),
                    }
                )
            entry["curve"] = curve
        out[kind] = entry
    return out


# --------------------------------------------------------------------------- running


def _late_or_fp(
    starts: Sequence[float], windows: list[tuple[float, float]], tolerance: float, recovery: float
) -> tuple[int, int]:
    """``(false positives, late events)`` among unmatched event start times."""
    fp = late = 0
    for s in starts:
        if any(off + tolerance < s <= off + tolerance + recovery for _, off in windows):
            late += 1
        else:
            fp += 1
    return fp, late


def _free_hours(
    t0: float, t1: float, windows: list[tuple[float, float]], tolerance: float, recovery: float
) -> float:
    """Collision-free time [h] of ``[t0, t1]`` outside ``[on, off + tolerance + recovery]``."""
    busy = 0.0
    for on, off in windows:
        a, b = max(on, t0), min(off + tolerance + recovery, t1)
        busy += max(0.0, b - a)
    return max(0.0, (t1 - t0) - busy) / 3600.0


def _identification(
    c: Any,
    n: int,
    log: Any,
    evals: dict[str, Any],
    events: dict[str, list[dict[str, Any]]],
    sigma: dict[str, np.ndarray | None],
    labels: Sequence[str],
    j: int,
    z: float,
) -> dict[str, Any]:
    """Per-collision isolation and force fields of a campaign row: the true contact link
    (tool0 = link n), the peak true external torque on its own joint, and per detector the
    isolated link, whether the collision is excluded from the isolation score (that torque
    below ``z`` sigma of the detector's residual noise), and the estimated peak force."""
    true_link = min(int(c.link), n)
    t = np.asarray(log.t, dtype=float)
    sel = c.active(t)
    tau = np.abs(np.asarray(log.tau_ext, dtype=float)[sel, true_link - 1])
    own = float(tau.max()) if tau.size else 0.0
    iso: dict[str, Any] = {}
    excl: dict[str, Any] = {}
    force: dict[str, Any] = {}
    for lab in labels:
        sd = sigma.get(lab)
        excl[lab] = None if sd is None else bool(own < z * float(sd[true_link - 1]))
        row = evals[lab]["collisions"][j]
        ev = events.get(lab, [])
        e = ev[row["event"]] if row["detected"] and row["event"] < len(ev) else None
        iso[lab] = None if e is None else (e.get("isolation") or {}).get("link")
        f = None if e is None else e.get("force")
        force[lab] = None if not f or f.get("peak") is None else round(float(f["peak"]), 3)
    return {
        "true_link": true_link,
        "tau_own_joint": round(own, 4),
        "isolation_excluded": excl,
        "isolated_link": iso,
        "force_estimate": force,
    }


def _identification_stats(rows: list[dict[str, Any]], label: str, n: int) -> dict[str, Any]:
    """Isolation accuracy (detected, not excluded), force ratios (est / true peak) of soft
    contacts on the last link or tool0 and, reported only, of hard ones."""
    det = [r for r in rows if r["delay"][label] is not None and "isolated_link" in r]
    excluded = [r for r in det if r["isolation_excluded"][label]]
    scored = [r for r in det if r["isolation_excluded"][label] is False]
    right = [r for r in scored if r["isolated_link"][label] == r["true_link"]]
    out: dict[str, Any] = {
        "isolation_scored": len(scored),
        "isolation_correct": len(right),
        "isolation_rate": round(len(right) / len(scored), 4) if scored else None,
        "isolation_excluded": len(excluded),
    }
    for kind in ("soft", "hard"):
        ratios = [
            r["force_estimate"][label] / r["force"]
            for r in det
            if r["kind"] == kind and r["true_link"] == n and r["force_estimate"][label]
        ]
        a = np.asarray(ratios)
        out[f"force_{kind}"] = {
            "n": int(a.size),
            "ratio_median": round(float(np.median(a)), 4) if a.size else None,
            "ratio_min": round(float(a.min()), 4) if a.size else None,
            "ratio_max": round(float(a.max()), 4) if a.size else None,
            "within_15pct": int(np.sum(np.abs(a - 1) <= 0.15)) if a.size else 0,
        }
    return out


def run_campaign(
    model_path: str | Path,
    settings: CampaignSettings,
    config: dict[str, Any] | None = None,
    outdir: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> CampaignResult:
    """Run a campaign (see the module docstring).

    Parameters
    ----------
    model_path : the identified ``model.json`` the detectors use.
    settings : the campaign.
    config : loaded config (``[simulation]``, ``[observers]``, ``[thresholds]``,
        ``[detection]``); the built-in one by default.
    outdir : where the thresholds files are written (``thresholds/``); none if None.
    progress : called with progress lines.
    """
    from ursafe.config import load_config
    from ursafe.detection.isolation import IsolationSettings
    from ursafe.detection.pipeline import (
        build_thresholds,
        detect_log,
        make_detector,
        parse_dual,
        parse_spec,
        read_thresholds,
    )
    from ursafe.estimation.model_file import load_model, resolve_friction_eps
    from ursafe.experiment.simulate import SimulationSettings, simulate, simulate_seeds
    from ursafe.io import write_json
    from ursafe.model import load_robot_config
    from ursafe.trajectory import load_trajectory

    say = progress or (lambda _m: None)
    cfg = config if config is not None else load_config()
    t_start = time.perf_counter()
    timings = {"simulate": 0.0, "detect": 0.0, "thresholds": 0.0}
    dc = cfg.get("detection", {})
    tc = cfg.get("thresholds", {})
    det = {
        "merge_gap": float(dc.get("merge_gap", 0.2)),
        "warmup": float(dc.get("warmup", 1.0)),
        "tolerance": float(dc.get("tolerance", 0.5)),
        "min_samples": int(dc.get("min_samples", 1)),
        "margin": float(tc.get("margin", 0.1)),
        "abs_margin": float(tc.get("abs_margin", 0.0)),
        "threshold_warmup": float(tc.get("warmup", 1.0)),
        "threshold_kind": str(tc.get("kind", "static")),
        "qdd_cutoff": float(tc.get("qdd_cutoff", 30.0)),
    }
    if settings.start < det["warmup"]:
        raise InputError(
            f"[evaluate] start = {settings.start:g} s is inside the detection warm-up "
            f"({det['warmup']:g} s): collisions there would be ignored"
        )
    # detectors and duals
    duals = [parse_dual(d) for d in settings.dual]
    spec_text = list(dict.fromkeys([*settings.detectors, *(s for p in duals for s in p)]))
    specs = [parse_spec(s) for s in spec_text]
    labels = [s.label for s in specs] + ["+".join(p) for p in duals]
    if len(set(labels)) != len(labels):
        raise InputError(f"[evaluate] duplicate detector configuration in {labels}")
    # model, robot, trajectories
    mp = Path(model_path)
    mf = load_model(mp)
    eps = resolve_friction_eps(mf, cfg)
    model, gains = mf.dynamics(eps), mf.drive_gains
    for s in specs:  # bad tunings fail now, not after the first simulations
        if s.name != "ur":
            make_detector(s, model, cfg)
    robot = load_robot_config(cfg)
    sim = SimulationSettings.from_config(cfg.get("simulation", {}))
    files = _trajectory_files(settings)
    trajs = {p.name: load_trajectory(p) for p in files}
    if len(trajs) != len(files):
        raise InputError("[evaluate] two trajectories have the same file name")
    runs, plan = plan_campaign(
        settings, {n: float(tr.period) for n, tr in trajs.items()}, robot, det["tolerance"]
    )
    n_sim = len(runs)
    say(
        f"[evaluate] {len(plan)} collision(s) on {len(trajs)} trajectorie(s) "
        f"({', '.join(trajs)}): {n_sim} simulated runs, detectors {', '.join(labels)}"
    )

    def run_sim(k: int, r: PlannedRun) -> Any:
        t0 = time.perf_counter()
        log = simulate(
            trajs[r.trajectory].evaluate,
            r.duration,
            sim.replace(seed=r.seed),
            robot=robot,
            collisions=[plan[i] for i in r.collisions],
            source=f"ursafe evaluate {r.role} run",
        )
        timings["simulate"] += time.perf_counter() - t0
        say(
            f"[evaluate] run {k}/{n_sim} {r.name} ({r.duration:g} s, {len(r.collisions)} "
            f"collision(s)), {eta(k, n_sim, time.perf_counter() - t_start)}"
        )
        return log

    # 1. thresholds
    rate = None
    if str(settings.false_alarm_rate).strip():
        from ursafe.detection.false_alarm import parse_rate

        rate = parse_rate(settings.false_alarm_rate)
    iso_settings = IsolationSettings.from_config(cfg.get("isolation", {}))
    k = 0
    free_logs: dict[str, list[tuple[str, Any]]] = {n: [] for n in trajs}
    for name in trajs:  # collision-free runs of one task share one plant integration
        mine = [r for r in runs if r.role == "free" and r.trajectory == name]
        if not mine:
            continue
        t0 = time.perf_counter()
        gen = simulate_seeds(
            trajs[name].evaluate, mine[0].duration, sim, [r.seed for r in mine], robot=robot,
            source="ursafe evaluate free run",
        )  # fmt: skip
        for r, log in zip(mine, gen, strict=True):
            k += 1
            free_logs[name].append((r.name, log))
            say(f"[evaluate] run {k}/{n_sim} {r.name} ({r.duration:g} s, collision-free)")
        timings["simulate"] += time.perf_counter() - t0
    groups = {n: free_logs[n] for n in trajs}
    if settings.thresholds == "global":
        everything = [x for n in trajs for x in free_logs[n]]
        groups = {"global": everything}
    th_by_group: dict[str, dict[str, Any]] = {}
    th_files: list[str] = []
    t0 = time.perf_counter()
    for g, logs in groups.items():
        doc = build_thresholds(
            model,
            gains,
            logs,
            specs,
            margin=det["margin"],
            abs_margin=det["abs_margin"],
            warmup=det["threshold_warmup"],
            config=cfg,
            model_path=str(mp),
            pi=mf.pi,
            kind=det["threshold_kind"],
            qdd_cutoff=det["qdd_cutoff"],
            dual=duals,
            false_alarm_rate=rate,
            block=settings.block or None,
            min_samples=det["min_samples"],
            seed=settings.seed,
        )
        if outdir is not None:
            path = Path(outdir) / "thresholds" / f"{Path(g).stem}.json"
            write_json(path, doc)
            th_files.append(str(path))
            th_by_group[g] = read_thresholds(path)
        else:  # in memory: the same parsing as read_thresholds
            import json
            import tempfile

            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "th.json"
                path.write_text(json.dumps(doc))
                th_by_group[g] = read_thresholds(path)
    timings["thresholds"] += time.perf_counter() - t0
    free_logs.clear()

    fp = {
        lab: {"free_run_events": 0, "collision_run_events": 0, "late_events": 0, "hours": 0.0}
        for lab in labels
    }
    rows: list[dict[str, Any]] = []
    for r in runs:
        if r.role == "free":
            continue
        k += 1
        log = run_sim(k, r)
        th = th_by_group["global" if settings.thresholds == "global" else r.trajectory]
        t0 = time.perf_counter()
        rep, _ = detect_log(
            model,
            gains,
            log,
            th,
            labels=[s.label for s in specs],
            merge_gap=det["merge_gap"],
            warmup=det["warmup"],
            tolerance=det["tolerance"],
            min_samples=det["min_samples"],
            log_name=r.name,
            pi=mf.pi,
            combos=duals,
            robot=robot,
            isolation=iso_settings,
        )
        timings["detect"] += time.perf_counter() - t0
        evs_by_label = {
            lab: [e for e in rep["events"] if e["observer"] == lab] for lab in rep["detectors"]
        }
        evs_by_label.update({lab: c["events"] for lab, c in rep["combos"].items()})
        sig_by_label = {}
        for lab in labels:
            first = lab if lab in th["detectors"] else lab.split("+")[0]
            sig_by_label[lab] = getattr(th["detectors"].get(first), "noise_std", None)
        t = np.asarray(log.t, dtype=float)
        t_lo, t_hi = float(t[0]) + det["warmup"], float(t[-1])
        gt = rep["ground_truth"]
        evals = {**gt["per_detector"], **gt["combos"]}
        windows = [(c["t_on"], c["t_off"]) for c in gt["collisions"]]
        if len(windows) != len(r.collisions):
            raise InputError(  # pragma: no cover - the slots keep collisions apart
                f"{r.name}: {len(windows)} labelled collision(s) for {len(r.collisions)} planned"
            )
        hours = _free_hours(t_lo, t_hi, windows, det["tolerance"], settings.recovery)
        for lab in labels:
            ev = evals[lab]
            n_fp, n_late = _late_or_fp(
                ev["false_positive_events"], windows, det["tolerance"], settings.recovery
            )
            key = "free_run_events" if r.role == "check" else "collision_run_events"
            fp[lab][key] += n_fp
            fp[lab]["late_events"] += n_late
            fp[lab]["hours"] += hours
        for j, idx in enumerate(r.collisions):
            c = plan[idx]
            row_gt = evals[labels[0]]["collisions"][j]
            rows.append(
                {
                    "index": idx,
                    "run": r.name,
                    "trajectory": r.trajectory,
                    "kind": c.kind,
                    "t": c.t,
                    "force": c.force,
                    "duration": c.duration,
                    "link": c.link,
                    "point": list(c.point),
                    "direction": list(c.direction),
                    "spec": c.spec(),
                    "peak_tau_ext": round(float(row_gt.get("peak_tau_ext", 0.0)), 4),
                    "joints_true": row_gt.get("joints_true", []),
                    "delay": {
                        lab: (
                            None
                            if not evals[lab]["collisions"][j]["detected"]
                            else round(float(evals[lab]["collisions"][j]["delay"]), 6)
                        )
                        for lab in labels
                    },
                    **_identification(
                        c,
                        robot.n,
                        log,
                        evals,
                        evs_by_label,
                        sig_by_label,
                        labels,
                        j,
                        iso_settings.z,
                    ),
                }
            )
    rows.sort(key=lambda x: x["index"])
    for lab in labels:
        h = fp[lab]["hours"]
        n = fp[lab]["free_run_events"] + fp[lab]["collision_run_events"]
        fp[lab]["hours"] = round(h, 6)
        fp[lab]["per_hour"] = round(n / h, 3) if h > 0 else None
    stats = {lab: _stats(rows, lab, settings) for lab in labels}
    for lab in labels:
        stats[lab]["identification"] = _identification_stats(rows, lab, robot.n)
    fa_statement = {
        g: {
            lab: th.false_alarm
            for lab, th in doc_th["detectors"].items()
            if getattr(th, "false_alarm", None)
        }
        for g, doc_th in th_by_group.items()
    }
    timings = {k2: round(v, 3) for k2, v in timings.items()}
    timings["total"] = round(time.perf_counter() - t_start, 3)
    return CampaignResult(
        settings=settings,
        detection=det,
        labels=labels,
        runs=[dataclasses.asdict(r) for r in runs],
        collisions=rows,
        false_positives=fp,
        stats=stats,
        timings=timings,
        model=str(mp),
        thresholds_files=th_files,
        false_alarm=fa_statement if rate is not None else {},
    )


# --------------------------------------------------------------------------- output


def _fmt(v: Any, nd: int = 0) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def report_markdown(res: CampaignResult) -> str:
    """The campaign's Markdown summary (table, false positives, figures)."""
    s = res.settings
    n_h = sum(1 for r in res.collisions if r["kind"] == "hard")
    any_fp = next(iter(res.false_positives.values()))
    lines = [
        "# ursafe evaluate — Monte Carlo detection statistics",
        "",
        f"{len(res.collisions)} simulated collisions ({n_h} hard, {len(res.collisions) - n_h} "
        f"soft; seed {s.seed}) on {len({r['trajectory'] for r in res.runs})} trajectories, "
        f"{sum(1 for r in res.runs if r['role'] == 'collision')} collision runs; thresholds "
        f"{s.thresholds}-specific from {s.free_runs} collision-free run(s) per trajectory; "
        f"false positives on {s.check_runs} more collision-free run(s) per trajectory and the "
        f"collision-free stretches of the collision runs ({any_fp['hours'] * 60:.1f} min in all).",
        "",
        "| detector | detected | hard rate | soft rate | hard delay median / mean (ms) "
        "| soft delay median / mean (ms) | false pos. | FP/h | late |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in res.table():
        lines.append(
            f"| {row['detector']} | {row['detected']} | {_fmt(row['hard_rate'], 3)} | "
            f"{_fmt(row['soft_rate'], 3)} | {_fmt(row['hard_delay_median_ms'])} / "
            f"{_fmt(row['hard_delay_mean_ms'])} | {_fmt(row['soft_delay_median_ms'])} / "
            f"{_fmt(row['soft_delay_mean_ms'])} | {row['fp']} | {_fmt(row['fp_per_hour'], 1)} | "
            f"{row['late']} |"
        )
    rule = (
        f"thresholds for a false-alarm rate of {s.false_alarm_rate} per detector"
        if str(s.false_alarm_rate).strip()
        else "thresholds by the paper's margin rule"
    )
    lines += [
        "",
        f"Smallest detected peak force [N] ({rule}):",
        "",
        "| detector | hard | soft |",
        "| --- | --- | --- |",
    ]
    for lab in res.labels:
        st = res.stats[lab]
        lines.append(
            f"| {lab} | {_fmt(st['hard']['min_detected_force'], 1)} | "
            f"{_fmt(st['soft']['min_detected_force'], 1)} |"
        )
    for g, per in res.false_alarm.items():
        for lab, fa in per.items():
            lo, hi = fa["ci90_per_hour"]
            lines.append(
                f"\n{g} / {lab}: expected {fa['expected_per_hour']:.3g} false alarms/h "
                f"(90 % interval {lo:.3g}–{hi:.3g}; {fa['n_blocks']} blocks of "
                f"{fa['block_s']:.3g} s)"
            )
    lines += [
        "",
        "## Isolation and contact force",
        "",
        "Isolated link (the last joint above z sigma at the event's peak) against the true "
        "contact link (tool0 = link 6), over detected collisions; *excluded*: the true "
        "external torque on the contact link's own joint stays below z sigma of that joint's "
        "residual noise (the link cannot be seen). Force: estimated peak / true peak for "
        "contacts on the last link or tool0, with the contact point assumed at the tool "
        "centre point ([isolation]); hard contacts are too short for a first-order "
        "observer, their ratio is reported only.",
        "",
        "| detector | isolation right | rate | excluded | soft force ratio median (min–max) "
        "| soft within 15 % | hard force ratio median (min–max) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for lab in res.labels:
        idn = res.stats[lab].get("identification")
        if not idn:
            continue
        fs, fh = idn["force_soft"], idn["force_hard"]
        lines.append(
            f"| {lab} | {idn['isolation_correct']}/{idn['isolation_scored']} | "
            f"{_fmt(idn['isolation_rate'], 3)} | {idn['isolation_excluded']} | "
            f"{_fmt(fs['ratio_median'], 3)} ({_fmt(fs['ratio_min'], 2)}–"
            f"{_fmt(fs['ratio_max'], 2)}) | {fs['within_15pct']}/{fs['n']} | "
            f"{_fmt(fh['ratio_median'], 3)} ({_fmt(fh['ratio_min'], 2)}–"
            f"{_fmt(fh['ratio_max'], 2)}) |"
        )
    lines += [
        "",
        "Delays from the contact start to the causal detection instant "
        f"(debounce {res.detection['min_samples']} samples); *late*: events within "
        f"{s.recovery:g} s after the tolerance window of a contact's end (not counted as false "
        "positives).",
        "",
        "![detection rate](detection_rate.png)",
        "",
        "![delay](delay.png)",
        "",
        "Timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in res.timings.items()),
        "",
    ]
    return "\n".join(lines)


def plot_campaign(res: CampaignResult, outdir: Path) -> list[Path]:
    """``detection_rate.png`` and ``delay.png``: curves against force, per kind."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullLocator

    from ursafe.io import atomic_path

    written = []
    for name, key, ylabel in (
        ("detection_rate.png", "rate", "detection rate"),
        ("delay.png", "delay_median_ms", "median delay [ms]"),
    ):
        fig, axes = plt.subplots(1, 2, figsize=(10.0, 4.0), squeeze=False)
        for ax, kind in zip(axes[0], ("hard", "soft"), strict=True):
            for i, lab in enumerate(res.labels):
                curve = res.stats[lab][kind].get("curve", [])
                x = [c["force_center"] for c in curve if c[key] is not None]
                y = [c[key] for c in curve if c[key] is not None]
                if x:
                    ls = "--" if "+" in lab else "-"
                    ax.plot(x, y, marker="o", ms=3, ls=ls, color=f"C{i % 10}", label=lab)
            ax.set_xscale("log")
            centres = [c["force_center"] for c in res.stats[res.labels[0]][kind].get("curve", [])]
            if centres:  # one plain tick per force bin
                ax.xaxis.set_minor_locator(NullLocator())
                ax.set_xticks(centres, [f"{c:.0f}" for c in centres])
            ax.set_xlabel("peak force [N] (bin centres)")
            ax.set_ylabel(ylabel)
            n = res.stats[res.labels[0]][kind]["n"]
            ax.set_title(f"{kind} collisions (n = {n})")
            ax.grid(True, lw=0.3, which="both")
            if key == "rate":
                ax.set_ylim(-0.03, 1.03)
        axes[0, 1].legend(fontsize=7, loc="best")
        fig.tight_layout()
        path = outdir / name
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        plt.close(fig)
        written.append(path)
    return written


def write_campaign(res: CampaignResult, outdir: str | Path) -> dict[str, Path]:
    """Write ``summary.json``, ``report.md`` and the plots into ``outdir`` (atomically)."""
    from ursafe.io import write_json, write_text

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"summary": out / "summary.json", "report": out / "report.md"}
    plots = plot_campaign(res, out)
    write_json(paths["summary"], res.to_dict())
    write_text(paths["report"], report_markdown(res))
    paths.update({p.stem: p for p in plots})
    return paths
