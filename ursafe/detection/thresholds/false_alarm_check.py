"""Checking a stated false-alarm rate on the simulator.

:func:`check_false_alarm_rates` calibrates thresholds for several rates on one long
collision-free run of a task (cut into blocks of one task period), then counts the
events of the same detectors on *unseen* collision-free runs of the task (fresh
noise seeds) long enough for ``min_expected`` alarms at every asserted rate, and
replays the given collisions with the calibrated bounds and with the paper's margin
rule (fitted, as ``ursafe run`` does, on a few one-period runs) to report their
detection delays side by side.

The simulator's noise is applied after the integration of the plant
(:func:`~ursafe.experiment.simulate.simulate_seeds`): every collision-free run of
the task shares one integration, which makes tens of simulated hours affordable.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError

if TYPE_CHECKING:
    from ursafe.detection.thresholds.false_alarm import FalseAlarmFit
    from ursafe.experiment.log import Log
    from ursafe.experiment.simulate import SimulationSettings
    from ursafe.model.robot import Robot
    from ursafe.observers import Observer
    from ursafe.observers.dynamics import DynamicsModel
    from ursafe.settings import Settings
    from ursafe.trajectory import Trajectory

__all__ = ["FalseAlarmCheck", "check_false_alarm_rates", "poisson_interval"]


def poisson_interval(count: int, conf: float = 0.9) -> tuple[float, float]:
    """Exact (Garwood) two-sided interval of a Poisson mean from ``count`` events."""
    from scipy.stats import chi2

    a = 1.0 - conf
    lo = 0.0 if count == 0 else float(chi2.ppf(a / 2, 2 * count) / 2)
    hi = float(chi2.ppf(1 - a / 2, 2 * count + 2) / 2)
    return lo, hi


@dataclass
class FalseAlarmCheck:
    """Result of :func:`check_false_alarm_rates`.

    Attributes
    ----------
    rows : one per (detector, bounds): ``detector``, ``bounds`` (a rate text or
        ``"margin rule"``), ``stated_per_hour``, ``expected_per_hour``, ``ci90_per_hour``
        (of the fit), ``events``, ``hours``, ``measured_per_hour``,
        ``measured_ci90_per_hour`` (Poisson), ``ratio`` (measured / stated),
        ``asserted`` (the rate is checked: enough time for ``min_expected`` alarms).
    collisions : one per collision: ``spec``, and per bounds and detector the delay [s]
        (None = missed).
    settings : what was run. timings : wall times [s].
    """

    rows: list[dict[str, Any]]
    collisions: list[dict[str, Any]]
    settings: dict[str, Any]
    timings: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": "ursafe-false-alarm-check/1",
            "settings": self.settings,
            "rows": self.rows,
            "collisions": self.collisions,
            "timings": self.timings,
        }

    def markdown(self) -> str:
        """The check as Markdown tables."""
        s = self.settings
        lines = [
            "# False-alarm rate: stated against measured",
            "",
            f"Task `{s['trajectory']}` (period {s['period']:g} s). Thresholds fitted on one "
            f"collision-free run of {s['calib_periods']} periods (seed {s['calib_seed']}, blocks "
            f"of one period, {s.get('phases', 1)} phase(s) each); measured on "
            f"{s['check_runs']} unseen collision-free runs of "
            f"{s['run_periods']} periods ({s['check_hours']:.2f} h, seeds from {s['seed']}). "
            f"Debounce {s['min_samples']} samples, merge gap {s['merge_gap']:g} s.",
            "",
            "| detector | bounds | stated /h | fit: expected /h (90 %) | events | hours "
            "| measured /h (90 %) | measured / stated | checked |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for r in self.rows:
            st = "–" if r["stated_per_hour"] is None else f"{r['stated_per_hour']:.3g}"
            ex = (
                "–"
                if r["expected_per_hour"] is None
                else f"{r['expected_per_hour']:.3g} ({r['ci90_per_hour'][0]:.3g}–"
                f"{r['ci90_per_hour'][1]:.3g})"
            )
            lo, hi = r["measured_ci90_per_hour"]
            ratio = "–" if r["ratio"] is None else f"{r['ratio']:.2f}"
            lines.append(
                f"| {r['detector']} | {r['bounds']} | {st} | {ex} | {r['events']} | "
                f"{r['hours']:.2f} | {r['measured_per_hour']:.3g} ({lo:.3g}–{hi:.3g}) | {ratio} | "
                f"{'yes' if r['asserted'] else 'reported'} |"
            )
        if self.collisions:
            bounds = list(self.collisions[0]["delay_ms"])
            dets = list(next(iter(self.collisions[0]["delay_ms"].values())))
            lines += [
                "",
                "Detection delays [ms] of the collisions, per bounds (– = missed):",
                "",
                "| collision | " + " | ".join(f"{d} @ {b}" for b in bounds for d in dets) + " |",
                "| --- | " + " | ".join("---" for _ in bounds for _ in dets) + " |",
            ]
            for c in self.collisions:
                cells = [
                    "–" if c["delay_ms"][b][d] is None else f"{c['delay_ms'][b][d]:.0f}"
                    for b in bounds
                    for d in dets
                ]
                lines.append(f"| `{c['spec']}` | " + " | ".join(cells) + " |")
        lines.append("")
        return "\n".join(lines)


def check_false_alarm_rates(
    model_path: str | Path,
    rates: Sequence[str] = ("1/10min", "1/h", "1/10h"),
    asserted: Sequence[str] = ("1/10min", "1/h"),
    config: Settings | Mapping[str, Any] | None = None,
    trajectory: str = "validation.json",
    detectors: Sequence[str] | None = None,
    calib_periods: int = 30,
    run_periods: int = 30,
    min_expected: float = 20.0,
    max_hours: float | None = None,
    seed: int = 0,
    collisions: Sequence[str] | None = None,
    shape: str = "gumbel",
    progress: Callable[[str], None] | None = None,
    phases: int = 1,
    method: str | None = None,
) -> FalseAlarmCheck:
    """Stated against measured false-alarm rates (see the module docstring).

    Parameters
    ----------
    model_path : identified ``model.json``.
    rates : rates to calibrate for (:func:`~ursafe.detection.thresholds.false_alarm.parse_rate`).
    asserted : those among ``rates`` whose check needs ``min_expected`` alarms: the
        unseen runs cover ``min_expected / rate`` hours for the lowest of them.
    config : the settings, or a merged config mapping (converted at once; None: the
        built-in config); ``[detection]``, ``[thresholds]``, ``[simulation]``, ``[run]``
        (free-run seeds, collisions and their run length of the margin rule).
    trajectory : the task (``trajectories/`` name or path).
    detectors : detector specs (default ``[detection] observers``).
    calib_periods : task periods in the calibration run (= blocks).
    run_periods : task periods per unseen run.
    max_hours : cap on the unseen time (None: as needed).
    seed : seeds of the calibration and unseen runs.
    shape, phases, method : tail model, phases per task period and method of
        :func:`~ursafe.detection.thresholds.false_alarm.calibrate_bounds` (method None:
        ``[thresholds] false_alarm_method``; "auto" is resolved by the fit, its choice
        recorded).
    collisions : SPEC strings replayed with both kinds of bounds (default ``[run]
        collisions``), one run of ``[run]``'s task length each.
    """
    from ursafe.settings import as_settings

    settings_ = as_settings(config)
    say = progress or (lambda _m: None)
    t_start = time.perf_counter()
    su = _setup(model_path, rates, asserted, settings_, trajectory, detectors, method)
    rc = settings_.run
    rng = np.random.default_rng(seed)
    free_seeds = [int(v) for v in rc.free_runs]
    cal = _calibrate(su, rng, calib_periods, free_seeds, seed, shape, phases)
    say(
        f"[false-alarm] calibrated {', '.join(rates)} on {calib_periods} periods of {su.tpath.name}"
    )
    unseen = _count_unseen(
        su, cal.bounds, rng, asserted, min_expected, max_hours, run_periods, say, t_start
    )
    rows = _rate_rows(su, cal, unseen, asserted, min_expected)
    specs_c = list(rc.collisions) if collisions is None else list(collisions)
    coll_rows = _collision_delays(su, cal.bounds, specs_c, rc.duration or su.period)
    timings = {k: round(v, 3) for k, v in su.timings.items()}
    timings["total"] = round(time.perf_counter() - t_start, 3)
    settings = {
        "model": str(Path(model_path)),
        "trajectory": su.tpath.name,
        "period": su.period,
        "rates": list(rates),
        "asserted": list(asserted),
        "detectors": list(su.observers),
        "calib_periods": calib_periods,
        "calib_seed": cal.calib_seed,
        "run_periods": run_periods,
        "check_runs": unseen.n_runs,
        "check_hours": unseen.hours,
        "min_expected": min_expected,
        "seed": seed,
        "min_samples": su.min_samples,
        "merge_gap": su.merge_gap,
        "margin_rule_seeds": free_seeds,
        "shape": shape,
        "phases": phases,
        "method": next(f.method for per in cal.fits.values() for f in per.values()),
    }
    return FalseAlarmCheck(rows=rows, collisions=coll_rows, settings=settings, timings=timings)


@dataclass
class _Setup:
    """What every step of :func:`check_false_alarm_rates` uses: the detection and
    threshold settings of the config, the parsed rates, the identified model and its
    detectors, the simulated robot, the task, and the wall times so far (``timings``:
    ``simulate`` and ``replay`` [s])."""

    merge_gap: float
    warmup: float
    th_warmup: float
    min_samples: int
    tolerance: float
    margin: float
    abs_margin: float
    fa_method: str
    rate_vals: dict[str, float]
    model: DynamicsModel
    gains: np.ndarray
    observers: dict[str, Observer | None]
    robot: Robot
    sim: SimulationSettings
    tpath: Path
    traj: Trajectory
    period: float
    timings: dict[str, float] = field(default_factory=lambda: {"simulate": 0.0, "replay": 0.0})

    def replay(self, log: Log) -> dict[str, np.ndarray]:
        """Every detector's estimate on ``log`` (its time added to ``timings``)."""
        from ursafe.detection.estimates import estimates_for_log

        t0 = time.perf_counter()
        est = estimates_for_log(log, self.model, self.gains, self.observers)
        self.timings["replay"] += time.perf_counter() - t0
        return est


def _setup(
    model_path: str | Path,
    rates: Sequence[str],
    asserted: Sequence[str],
    settings: Settings,
    trajectory: str,
    detectors: Sequence[str] | None,
    method: str | None,
) -> _Setup:
    """The settings, rates, model, detectors and task of the check.

    Raises
    ------
    InputError
        An asserted rate not among ``rates``, or no such trajectory.
    """
    from ursafe.config import TRAJECTORY_DIR
    from ursafe.detection.estimates import make_detector
    from ursafe.detection.specs import parse_spec
    from ursafe.detection.thresholds.false_alarm import parse_rate
    from ursafe.estimation.model_file import load_model, resolve_friction_eps
    from ursafe.experiment.simulate import SimulationSettings
    from ursafe.model import load_robot
    from ursafe.trajectory import load_trajectory

    dc, tc = settings.detection, settings.thresholds
    merge_gap, warmup, th_warmup = dc.merge_gap, dc.warmup, tc.warmup
    min_samples, tolerance = dc.min_samples, dc.tolerance
    margin, abs_margin = tc.margin, tc.abs_margin
    fa_method = method or tc.false_alarm_method  # "auto" is resolved by the fit
    rate_vals = {r: parse_rate(r) for r in rates}
    bad = [r for r in asserted if r not in rate_vals]
    if bad:
        raise InputError(f"false-alarm check: asserted rate(s) {bad} not among {list(rates)}")
    specs = [parse_spec(s) for s in (detectors or dc.observers)]
    mf = load_model(Path(model_path))
    model, gains = mf.dynamics(resolve_friction_eps(mf, settings)), mf.drive_gains
    observers: dict[str, Observer | None] = {
        s.label: make_detector(s, model, settings) for s in specs
    }
    robot = load_robot()
    sim = SimulationSettings.from_config(settings.simulation)
    tpath = Path(trajectory)
    if not tpath.is_file():
        tpath = TRAJECTORY_DIR / trajectory
    if not tpath.is_file():
        raise InputError(f"false-alarm check: trajectory {trajectory!r} not found")
    traj = load_trajectory(tpath)
    return _Setup(
        merge_gap=merge_gap,
        warmup=warmup,
        th_warmup=th_warmup,
        min_samples=min_samples,
        tolerance=tolerance,
        margin=margin,
        abs_margin=abs_margin,
        fa_method=fa_method,
        rate_vals=rate_vals,
        model=model,
        gains=gains,
        observers=observers,
        robot=robot,
        sim=sim,
        tpath=tpath,
        traj=traj,
        period=float(traj.period),
    )


@dataclass
class _Calibration:
    """The bounds of every rate and of the margin rule (bounds text -> label ->
    ``(lower, upper)``), the false-alarm fits of the rates (rate -> label -> fit) and
    the calibration run's seed."""

    bounds: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]
    fits: dict[str, dict[str, FalseAlarmFit]]
    calib_seed: int


#: The bounds of the paper's margin rule, beside the rates'.
_MARGIN_RULE = "margin rule"


def _calibrate(
    su: _Setup,
    rng: np.random.Generator,
    calib_periods: int,
    free_seeds: list[int],
    seed: int,
    shape: str,
    phases: int,
) -> _Calibration:
    """Bounds for every rate from one long run cut into task periods, and the margin
    rule's from the ``free_seeds`` one-period runs."""
    from ursafe.detection.thresholds.false_alarm import calibrate_bounds
    from ursafe.detection.thresholds.static import compute_thresholds
    from ursafe.experiment.simulate import simulate_seeds

    period, observers = su.period, su.observers
    t0 = time.perf_counter()
    calib_seed = int(rng.integers(1, 2**31 - 1))
    (calib,) = simulate_seeds(
        su.traj.evaluate, calib_periods * period, su.sim, [calib_seed], robot=su.robot
    )
    free = list(simulate_seeds(su.traj.evaluate, period, su.sim, free_seeds, robot=su.robot))
    su.timings["simulate"] += time.perf_counter() - t0
    est_c = su.replay(calib)
    bounds: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    fits: dict[str, dict[str, FalseAlarmFit]] = {}
    for r, val in su.rate_vals.items():
        bounds[r], fits[r] = {}, {}
        for lab in observers:
            fit = calibrate_bounds(
                [est_c[lab]],
                [calib.t],
                val,
                period,
                su.th_warmup,
                su.min_samples,
                200,
                seed,
                shape,
                phases,
                su.fa_method,
            )
            bounds[r][lab] = (fit.lower, fit.upper)
            fits[r][lab] = fit
    bounds[_MARGIN_RULE] = {}
    free_est = [su.replay(lg) for lg in free]
    for lab in observers:
        th = compute_thresholds(
            [e[lab] for e in free_est],
            su.margin,
            su.abs_margin,
            [lg.t for lg in free],
            su.th_warmup,
        )
        bounds[_MARGIN_RULE][lab] = (th.lower, th.upper)
    return _Calibration(bounds, fits, calib_seed)


@dataclass
class _Unseen:
    """The events on the unseen runs (bounds text -> label -> count), the hours they
    cover after the warm-up and the number of runs."""

    counts: dict[str, dict[str, int]]
    hours: float
    n_runs: int


def _count_unseen(
    su: _Setup,
    bounds: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]],
    rng: np.random.Generator,
    asserted: Sequence[str],
    min_expected: float,
    max_hours: float | None,
    run_periods: int,
    say: Callable[[str], None],
    t_start: float,
) -> _Unseen:
    """Count every detector's events with every set of bounds on unseen collision-free
    runs, long enough for ``min_expected`` alarms at the lowest asserted rate."""
    from ursafe.detection.events import detect_events
    from ursafe.experiment.simulate import simulate_seeds

    rate_vals, warmup = su.rate_vals, su.warmup
    lowest = min(rate_vals[r] for r in asserted) if asserted else max(rate_vals.values())
    hours_needed = min_expected / lowest
    if max_hours is not None:
        hours_needed = min(hours_needed, max_hours)
    run_s = run_periods * su.period
    usable_h = (run_s - warmup) / 3600.0
    n_runs = max(1, int(math.ceil(hours_needed / usable_h)))
    seeds = [int(v) for v in rng.integers(1, 2**31 - 1, size=n_runs)]
    counts = {b: {lab: 0 for lab in su.observers} for b in bounds}
    hours = 0.0
    gen = simulate_seeds(su.traj.evaluate, run_s, su.sim, seeds, robot=su.robot)
    for k in range(n_runs):
        t0 = time.perf_counter()
        log = next(gen)
        su.timings["simulate"] += time.perf_counter() - t0
        est = su.replay(log)
        t = np.asarray(log.t, dtype=float)
        hours += (t[-1] - t[0] - warmup) / 3600.0
        for b, per in bounds.items():
            for lab, (lo, hi) in per.items():
                ev = detect_events(t, est[lab], lo, hi, lab, su.merge_gap, warmup, su.min_samples)
                counts[b][lab] += len(ev)
        if (k + 1) % 10 == 0 or k + 1 == n_runs:
            say(
                f"[false-alarm] unseen run {k + 1}/{n_runs} ({hours:.2f} h), "
                f"{time.perf_counter() - t_start:.0f} s elapsed"
            )
    return _Unseen(counts, hours, n_runs)


def _rate_rows(
    su: _Setup, cal: _Calibration, unseen: _Unseen, asserted: Sequence[str], min_expected: float
) -> list[dict[str, Any]]:
    """One row per (bounds, detector): stated, fitted and measured rates
    (:attr:`FalseAlarmCheck.rows`)."""
    rows = []
    hours = unseen.hours
    for b in cal.bounds:
        for lab in su.observers:
            n_ev = unseen.counts[b][lab]
            p_lo, p_hi = poisson_interval(n_ev)
            stated = su.rate_vals.get(b)
            fit_b = cal.fits.get(b, {}).get(lab)
            rows.append(
                {
                    "detector": lab,
                    "bounds": b,
                    "stated_per_hour": stated,
                    "expected_per_hour": None if fit_b is None else fit_b.expected_per_hour,
                    "ci90_per_hour": None if fit_b is None else list(fit_b.ci90_per_hour),
                    "events": n_ev,
                    "hours": hours,
                    "measured_per_hour": n_ev / hours,
                    "measured_ci90_per_hour": [p_lo / hours, p_hi / hours],
                    "ratio": None if stated is None else (n_ev / hours) / stated,
                    "asserted": b in asserted
                    and stated is not None
                    and stated * hours >= min_expected,
                    "lower": cal.bounds[b][lab][0].tolist(),
                    "upper": cal.bounds[b][lab][1].tolist(),
                }
            )
    return rows


def _collision_delays(
    su: _Setup,
    bounds: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]],
    specs_c: Sequence[str],
    run_len: float,
) -> list[dict[str, Any]]:
    """Each collision ``SPEC`` simulated once (seed 200 + its index) and its detection
    delay [ms] with every set of bounds (:attr:`FalseAlarmCheck.collisions`)."""
    from ursafe.detection.events import detect_events
    from ursafe.experiment.collisions import parse_collision
    from ursafe.experiment.simulate import simulate_seeds

    tolerance, warmup = su.tolerance, su.warmup
    coll_rows = []
    for i, spec in enumerate(specs_c):
        col = parse_collision(spec)
        t0 = time.perf_counter()
        (log,) = simulate_seeds(
            su.traj.evaluate, max(run_len, col.t_end + tolerance + 1.0), su.sim, [200 + i],
            collisions=[col], robot=su.robot,
        )  # fmt: skip
        su.timings["simulate"] += time.perf_counter() - t0
        est = su.replay(log)
        t = np.asarray(log.t, dtype=float)
        on_idx = np.flatnonzero(np.asarray(log.collision) > 0)
        t_on, t_off = float(t[on_idx[0]]), float(t[on_idx[-1]])
        delays: dict[str, dict[str, float | None]] = {}
        for b, per in bounds.items():
            delays[b] = {}
            for lab, (lo, hi) in per.items():
                ev = detect_events(t, est[lab], lo, hi, lab, su.merge_gap, warmup, su.min_samples)
                hit = next((e for e in ev if t_on <= e.t_start <= t_off + tolerance), None)
                delays[b][lab] = None if hit is None else round(1000 * (hit.t_start - t_on), 3)
        coll_rows.append({"spec": spec, "delay_ms": delays})
    return coll_rows
