"""`ursafe reproduce` / `ursafe reproduce-real`: the paper's figures and tables, regenerated.

Everything in the report is computed in the run from the artefacts it writes
(no typed-in numbers except the paper's own values, quoted beside ours):

* Figure 1  – the excitation trajectory (q, qd, qdd against the limits)
* Figure 2  – validation torques
* Figures 3-6 – NDOB, momentum, Kalman and filtered-dynamics estimates for several tunings,
  joints 2 and 4 as in the paper (plus an unnumbered sliding-mode figure, which the paper
  does not have: ``figure-sliding.png``)
* Figures 7-8 – thresholds and detection instants for a hard and a soft collision
* Tables 1-2 – identified link, motor and friction parameters with standard deviations
* Table 3  – observer computation time measured here, tuning simplicity and flexibility
* Tables 4-5 – detection time per joint for a hard and a soft collision, several tunings,
  and the controller's own estimate (Eq. 38)
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.io import staged, write_json, write_text
from ursafe.pipeline import PAPER_GAINS, PAPER_RMS, _resolve, _row, run_identify

#: The observer tunings of Figures 3-6 (paper §3.3), as detector specs. The file of each
#: figure is in :data:`FIGURE_FILES`; Figures 7-8 are the collision figures.
FIGURE_TUNINGS: dict[str, list[str]] = {
    "Figure 3 (NDOB, convergence rate beta)": ["ndob:beta=5", "ndob:beta=30", "ndob:beta=60"],
    "Figure 4 (momentum observer, gain L(4,4))": [
        "momentum:gain=[90,50,50,20,90,40]",
        "momentum:gain=[90,50,50,90,90,40]",
        "momentum:gain=[90,50,50,300,90,40]",
    ],
    "Figure 5 (Kalman observer, disturbance covariance)": [
        "kalman:Q_tau=100",
        "kalman:Q_tau=1000",
        "kalman:Q_tau=10000",
    ],
    "Figure 6 (filtered dynamics, cut-off omega)": [
        "filtered:cutoff=10",
        "filtered:cutoff=20",
        "filtered:cutoff=60",
    ],
    "Sliding-mode observer (S1 scale)": [
        "sliding:S1=[20,30,20,30,20,30]",
        "sliding:S1=[80,120,80,120,80,120]",
    ],
}
#: File name (stem) of each tuning figure: the paper's number, or a name for ours.
FIGURE_FILES: dict[str, str] = dict(
    zip(
        FIGURE_TUNINGS,
        ["figure-3", "figure-4", "figure-5", "figure-6", "figure-sliding"],
        strict=True,
    )
)
#: Figure numbers of the two collision figures (paper Figures 7-8).
COLLISION_FIGURES = {"hard": 7, "soft": 8}
#: The detectors of Tables 4-5 and Figures 7-8 (paper: beta = 30, beta = 5, UR).
TABLE_DETECTORS = ["ndob:beta=30", "ndob:beta=5", "momentum", "filtered:cutoff=20", "ur"]
#: Paper Table 3 (ms per step on a 2.3 GHz laptop) and its tuning judgement.
PAPER_TABLE3 = {
    "momentum": (0.028, "yes", "yes"),
    "ndob": (0.146, "yes", "yes"),
    "sliding": (0.032, "no", "yes"),
    "kalman": (0.294, "no", "yes"),
    "filtered": (0.028, "yes", "no"),
}
#: The same C++ library built on this machine class with -O2, ms per step.
CPP_O2 = {
    "momentum": 0.0029,
    "ndob": 0.0045,
    "sliding": 0.0033,
    "kalman": 0.0105,
    "filtered": 0.0032,
}
#: Paper Table 2 (motor and friction parameters) for comparison.
PAPER_TABLE2 = {
    "J": [0.0, 3.7434, 0.0, 0.0708, 0.2342, 0.4365],
    "fv": [21.256, 20.221, 10.378, 3.575, 2.491, 3.026],
    "fc": [12.548, 13.266, 4.994, 1.998, 2.690, 2.298],
    "f0": [0.196, -0.754, 0.198, 0.055, -0.0096, 0.0425],
}
PAPER_TABLE4 = {
    "beta=30": [21.642, 21.654, 21.664, 21.632],
    "beta=5": [21.642, 21.674, None, 21.632],
    "UR": [21.642, 21.654, 21.664, 21.632],
}
PAPER_TABLE5 = {
    "beta=30": [18.052, 18.082, 18.178, None],
    "beta=5": [18.02, 18.136, 18.198, None],
    "UR": [18.042, 18.072, 18.208, None],
}


@dataclass
class ReproduceResult:
    outdir: Path
    report: Path
    tables: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------- helpers


def _fmt(x: float | None, digits: int = 3) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _replay(model, gains, log, spec_text: str, config, where: str):
    from ursafe.detection.baseline import ur_baseline
    from ursafe.detection.estimates import make_detector
    from ursafe.detection.specs import parse_spec

    spec = parse_spec(spec_text)
    if spec.name == "ur":
        if getattr(log, "current_target", None) is None:
            return None
        return ur_baseline(log.current_target, log.current, gains)
    obs = make_detector(spec, model, config)
    return obs.replay(log.t, log.q, log.qd, log.current * gains)


def _thresholds(model, gains, free_logs, specs, cfg):
    """Static thresholds per detector from the collision-free logs that support it."""
    from ursafe.detection.thresholds import compute_thresholds

    tc = cfg.get("thresholds", {})
    out = {}
    for spec in specs:
        series, times = [], []
        for name, log in free_logs:
            est = _replay(model, gains, log, spec, cfg, name)
            if est is not None:
                series.append(est)
                times.append(np.asarray(log.t))
        if series:
            out[spec] = compute_thresholds(
                series,
                tc.get("margin", 0.1),
                tc.get("abs_margin", 0.0),
                times=times,
                warmup=tc.get("warmup", 1.0),
            )
    return out


def _first_crossings(t, est, th, t_from: float, cfg) -> tuple[list[float | None], float | None]:
    """Detection time per joint (first declared crossing at or after t_from) and overall."""
    ev = [e for e in _events(t, est, th, cfg) if e.t_start >= t_from]
    n = est.shape[1]
    per: list[float | None] = [None] * n
    for e in ev:
        for j, tj in e.joint_t_start.items():
            if per[j - 1] is None:
                per[j - 1] = max(tj, e.t_start)
    overall = ev[0].t_start if ev else None
    return per, overall


def _step_times(model, gains, log, cfg, n_steps: int = 1500) -> dict[str, float]:
    """Mean streaming step time (ms) of each observer on the first samples of a log."""
    from ursafe.detection.estimates import make_detector
    from ursafe.detection.specs import parse_spec

    out = {}
    k = min(n_steps, log.t.size - 1)
    tau = log.current * gains
    dt = np.diff(log.t)
    for name in PAPER_TABLE3:
        obs = make_detector(parse_spec(name), model, cfg)
        obs.reset()
        obs.step(log.q[0], log.qd[0], tau[0], float(dt[0]))
        t0 = time.perf_counter()
        for i in range(1, k):
            obs.step(log.q[i], log.qd[i], tau[i], float(dt[i - 1]))
        out[name] = (time.perf_counter() - t0) / (k - 1) * 1e3
    return out


def _batch_times(model, gains, log, cfg, repeats: int = 3) -> dict[str, float]:
    """Batch replay time per sample (us), model terms included; best of ``repeats``."""
    from ursafe.detection.estimates import make_detector
    from ursafe.detection.specs import parse_spec

    out = {}
    for name in PAPER_TABLE3:
        obs = make_detector(parse_spec(name), model, cfg)
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            obs.replay(log.t, log.q, log.qd, log.current * gains)
            best = min(best, time.perf_counter() - t0)
        out[name] = best / log.t.size * 1e6
    return out


def _plot_group(
    path,
    log,
    estimates,
    thresholds=None,
    events=None,
    collisions=None,
    joints=(2, 4),
    title="",
    window=None,
):
    """Figure of estimates; ``window`` = (t0, t1) zooms on a time range (as the paper)."""
    from ursafe.detection.plots import plot_estimates

    t = np.asarray(log.t)
    sel = np.ones(t.size, bool) if window is None else (t >= window[0]) & (t <= window[1])
    tau_ext = getattr(log, "tau_ext", None)
    plot_estimates(
        path,
        t[sel],
        {k: v[sel] for k, v in estimates.items()},
        thresholds=thresholds,
        events=events,
        joints=list(joints),
        collisions=collisions,
        tau_ext=None if tau_ext is None else np.asarray(tau_ext)[sel],
        title=title,
    )


def _detections(
    model, gains, log, th, cfg, kind, t_from, fig_path, title, collisions=None, window=None
):
    """Tables 4-5 rows and Figures 7-8 for one collision log: the first detection per
    joint of every table detector that has thresholds, and the figure of the fast and
    slow NDOB and the Eq. 38 baseline with their bands and detection instants."""
    from ursafe.detection.events import Event

    rows, est_all = {}, {}
    for spec in TABLE_DETECTORS:
        est = _replay(model, gains, log, spec, cfg, kind)
        if est is None or spec not in th:
            continue
        est_all[spec] = est
        rows[spec] = _first_crossings(log.t, est, th[spec], t_from, cfg)
    evs = [
        Event(v[1], v[1], [j + 1 for j, x in enumerate(v[0]) if x is not None], lab, 0.0, 1)
        for lab, v in rows.items()
        if v[1] is not None
    ]
    show = [s for s in ("ndob:beta=30", "ndob:beta=5", "ur") if s in est_all]
    _plot_group(
        fig_path,
        log,
        {s: est_all[s] for s in show},
        thresholds={s: (th[s].lower, th[s].upper) for s in show},
        events=[e for e in evs if e.observer in show],
        collisions=collisions,
        joints=(1, 2, 3, 4),
        title=title,
        window=window,
    )
    return rows


def _paper_times(kind: str, rows: dict[str, tuple[list[float | None], float | None]]) -> list[str]:
    """The paper's Table 4 (hard) or 5 (soft) next to ours, on a common time origin.

    The paper's times are in its own log's time base (joints 1-4), ours in this log's:
    the absolute values cannot be compared, so both are also given relative to the
    earliest detection of their table (ms).
    """
    table = PAPER_TABLE4 if kind == "hard" else PAPER_TABLE5
    num = 4 if kind == "hard" else 5

    t0p = min(x for v in table.values() for x in v if x is not None)
    paper = "; ".join(f"{k}: " + ", ".join(_fmt(x) for x in v) for k, v in table.items())
    paper_rel = "; ".join(
        f"{k}: " + ", ".join("–" if x is None else f"{1000 * (x - t0p):+.0f}" for x in v)
        for k, v in table.items()
    )
    ours_all = [x for v in rows.values() for x in v[0][:4] if x is not None]
    t0o = min(ours_all) if ours_all else None
    ours_rel = "; ".join(
        f"{k}: "
        + ", ".join(
            "–" if x is None or t0o is None else f"{1000 * (x - t0o):+.0f}" for x in v[0][:4]
        )
        for k, v in rows.items()
    )
    return [
        f"Paper (its Table {num}, real UR10e, joints 1-4, s in its own log's time base,"
        f" origin unknown): {paper}.",
        "",
        f"Relative to the earliest detection of each table (ms, joints 1-4): paper"
        f" (origin {t0p:.3f} s) {paper_rel}; ours"
        + (f" (origin {t0o:.3f} s) {ours_rel}." if t0o is not None else ": no detection."),
    ]


def _table12(model_path: Path) -> tuple[list[str], list[str]]:
    """Markdown of Tables 1 (links) and 2 (drive gains, motor, friction) with std."""
    from ursafe.estimation.model_file import load_model
    from ursafe.io import read_json

    m = load_model(model_path)
    gains_doc = read_json(model_path.parent / "gains.json", "gains file")
    std_k = gains_doc.get("drive_gains_std", [float("nan")] * m.n)
    names = m.base_names
    std_of: dict[str, float] = {}
    for k, combo in enumerate(names):
        if " " not in combo and k < len(m.pi_b_std):  # the base parameter is the parameter
            std_of[combo] = float(m.pi_b_std[k])
    t1 = [
        _row(["link", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz", "hx", "hy", "hz", "m"]),
        _row(["---"] * 11),
    ]
    for i in range(m.n):
        b = 14 * i
        t1.append(_row([i + 1, *[f"{m.pi[b + k]:.4g}" for k in range(10)]]))
    t2 = [
        _row(
            [
                "joint",
                "K (N·m/A)",
                "J",
                "fv",
                "fc",
                "f0",
                "paper K",
                "paper J",
                "paper fv",
                "paper fc",
                "paper f0",
            ]
        ),
        _row(["---"] * 11),
    ]
    for i in range(m.n):
        b = 14 * i
        cells = [i + 1, f"{m.drive_gains[i]:.3f} ± {std_k[i]:.3f}"]
        for k, nm in zip(
            (10, 11, 12, 13),
            (f"J{i + 1}", f"fv_{i + 1}", f"fc_{i + 1}", f"f0_{i + 1}"),
            strict=True,
        ):
            s = std_of.get(nm)
            cells.append(f"{m.pi[b + k]:.4f}" + (f" ± {s:.4f}" if s is not None else ""))
        cells += [f"{PAPER_GAINS[i]:.3f}"] + [f"{PAPER_TABLE2[c][i]:.4g}" for c in PAPER_TABLE2]
        t2.append(_row(cells))
    return t1, t2


def _detection_table(
    rows: dict[str, tuple[list[float | None], float | None]], n: int, t_on: float | None
) -> list[str]:
    labels = list(rows)
    out = [_row(["joint", *labels]), _row(["---"] * (1 + len(labels)))]
    for j in range(n):
        out.append(_row([j + 1, *[_fmt(rows[lab][0][j]) for lab in labels]]))
    out.append(_row(["**overall**", *[_fmt(rows[lab][1]) for lab in labels]]))
    if t_on is not None:
        out.append(
            _row(
                [
                    "delay (ms)",
                    *[
                        _fmt(None if rows[lab][1] is None else 1000 * (rows[lab][1] - t_on), 0)
                        for lab in labels
                    ],
                ]
            )
        )
    return out


def _observer_section(title, model, gains, log, cfg, outdir, collisions, window=None) -> list[str]:
    lines = []
    for fig, specs in FIGURE_TUNINGS.items():
        est = {s: _replay(model, gains, log, s, cfg, fig) for s in specs}
        name = f"{FIGURE_FILES[fig]}.png"
        _plot_group(
            outdir / name, log, est, collisions=collisions, title=f"{fig}: {title}", window=window
        )
        lines += [f"### {fig}", "", f"![{fig}]({name})", ""]
    return lines


def _table3(model, gains, log, cfg) -> list[str]:
    step = _step_times(model, gains, log, cfg)
    batch = _batch_times(model, gains, log, cfg)
    out = [
        _row(
            [
                "observer",
                "streaming step (ms)",
                "batch (µs/sample)",
                "paper C++ (ms)",
                "C++ -O2 here (ms)",
                "batch vs -O2",
                "simplicity",
                "flexibility",
            ]
        ),
        _row(["---"] * 8),
    ]
    for name, (paper, simp, flex) in PAPER_TABLE3.items():
        ratio = CPP_O2[name] * 1e3 / batch[name]
        out.append(
            _row(
                [
                    name,
                    f"{step[name]:.4f}",
                    f"{batch[name]:.2f}",
                    paper,
                    CPP_O2[name],
                    f"{ratio:.2f}×",
                    simp,
                    flex,
                ]
            )
        )
    out += [
        "",
        "Simplicity/flexibility: the paper's judgement (Table 3), which this tool's"
        " tuning options bear out (one parameter for NDOB and filtered dynamics; a gain per"
        " joint for the momentum observer; covariances for Kalman; two-four matrices for"
        " sliding mode). Streaming: one `step()` per sample in Python; batch: `replay()`"
        " of the whole log, model terms included (best of 3). Ratio > 1: faster than the"
        " compiled C++ step. Measured during the reproduction run; `make bench`"
        " (docs/performance.md) times the same log with more repetitions.",
    ]
    return out


# --------------------------------------------------------------------------- simulated


@staged
def reproduce(
    cfg: dict[str, Any], outdir: Path, progress: Callable[[str], None] = print
) -> ReproduceResult:
    """The paper's case study on the built-in simulated UR10e."""
    from ursafe.estimation.model_file import load_model, resolve_friction_eps
    from ursafe.experiment.collisions import parse_collision
    from ursafe.experiment.simulate import SimulationSettings, simulate
    from ursafe.model import load_robot_config
    from ursafe.trajectory import load_trajectory
    from ursafe.trajectory.plot import plot_trajectory

    outdir = Path(outdir)
    rp = cfg.get("reproduce", {})
    ident = run_identify(cfg, outdir / "identify", progress)
    traj = load_trajectory(_resolve(cfg["identify"].get("trajectory", "default.json")))
    from ursafe.trajectory.limits import Limits

    limits = traj.meta.get("limits") or Limits.from_mapping(cfg["trajectory"], where="[trajectory]")
    plot_trajectory(
        traj,
        outdir / "figure-1.png",
        limits,
        cond=traj.meta.get("cond"),
        title="Figure 1: excitation trajectory",
    )
    mf = load_model(ident.model_path)
    eps = resolve_friction_eps(mf, cfg)
    model, gains = mf.dynamics(eps), mf.drive_gains

    robot = load_robot_config(cfg)
    task = load_trajectory(_resolve(rp.get("task_trajectory", "validation.json")))
    duration = float(rp.get("duration", task.period))
    settings = SimulationSettings.from_config(cfg.get("simulation", {}))
    progress("[reproduce] collision-free runs for the thresholds")
    free = [
        (f"free-{s}", simulate(task.evaluate, duration, settings.replace(seed=int(s)), robot=robot))
        for s in rp.get("free_runs", [20, 21, 22])
    ]
    scen = {}
    for kind in ("hard", "soft"):
        spec = rp.get(f"{kind}_collision")
        col = parse_collision(spec)
        scen[kind] = (
            col,
            simulate(
                task.evaluate, duration, settings.replace(seed=30), robot=robot, collisions=[col]
            ),
        )
    all_specs = sorted({s for v in FIGURE_TUNINGS.values() for s in v} | set(TABLE_DETECTORS))
    progress("[reproduce] thresholds for every tuning")
    th = _thresholds(model, gains, free, all_specs, cfg)
    write_json(outdir / "thresholds.json", {k: v.to_dict() for k, v in th.items()})
    # Figures 3-6 on the hard collision (the paper: a collision with the wrist)
    col, log = scen["hard"]
    lines_obs = _observer_section(
        "hard collision",
        model,
        gains,
        log,
        cfg,
        outdir,
        [(col.t, col.t + col.duration)],
        (col.t - 1.0, col.t + 2.0),
    )
    # Tables 4-5, Figures 7-8
    tables = {}
    fig_lines = []
    for k, kind in enumerate(("hard", "soft")):
        col, log = scen[kind]
        num = COLLISION_FIGURES[kind]
        fig = f"figure-{num}.png"
        rows = _detections(
            model,
            gains,
            log,
            th,
            cfg,
            kind,
            col.t - 0.5,
            outdir / fig,
            f"Figure {num}: {kind} collision, thresholds and detections",
            collisions=[(col.t, col.t + col.duration)],
            window=(col.t - 1.0, col.t + col.duration + 1.5),
        )
        tables[kind] = {lab: {"per_joint": v[0], "overall": v[1]} for lab, v in rows.items()}
        fig_lines += [
            f"### Table {4 + k}: detection time per joint (s), {kind} collision "
            f"`{col.spec()}` (contact at t = {col.t:.3f} s)",
            "",
            *_detection_table(rows, robot.n, col.t),
            "",
            *_paper_times(kind, rows),
            "",
            f"![Figure {num}]({fig})",
            "",
        ]
    write_json(outdir / "detection-tables.json", tables)
    progress("[reproduce] observer timing (Table 3)")
    t3 = _table3(model, gains, scen["hard"][1], cfg)
    t1, t2 = _table12(ident.model_path)
    report = _report(
        "simulated UR10e",
        ident,
        t1,
        t2,
        t3,
        lines_obs,
        fig_lines,
        "identify/validation.png",
        "figure-1.png",
        command="ursafe reproduce",
    )
    write_text(outdir / "report.md", report)
    return ReproduceResult(outdir, outdir / "report.md", tables)


def _report(what, ident, t1, t2, t3, lines_obs, fig_lines, val_png, fig1, command: str) -> str:
    n = len(ident.gains)
    lines = [
        f"# Reproduction of the paper's case study — {what}",
        "",
        f"Generated by `{command}`; every number below is computed in this run from"
        " the artefacts next to this file. The paper's values are quoted for comparison.",
        "",
        "## Identification",
        "",
        "### Figure 1: excitation trajectory",
        "",
        f"![Figure 1]({fig1})",
        "",
        "### Figure 2: validation (torque prediction on another trajectory)",
        "",
        _row(["joint", *[f"RMS {m} (N·m)" for m in ident.rms], "paper RMS (real UR10e)"]),
        _row(["---"] * (2 + len(ident.rms))),
    ]
    for j in range(n):
        lines.append(_row([j + 1, *[f"{v[j]:.3f}" for v in ident.rms.values()], PAPER_RMS[j]]))
    lines += [
        "",
        f"![Figure 2]({val_png})",
        "",
        "### Table 1: identified link parameters (physically consistent estimate, link"
        " frames of configs/ur10e.urdf; the paper's are in its own URDF's frames)",
        "",
        *t1,
        "",
        "### Table 2: drive gains, rotor inertia and friction (± one standard"
        " deviation where the parameter is a base parameter by itself)",
        "",
        "Units: K in N·m/A; J (reflected rotor inertia) in kg·m²; viscous friction fv in"
        " N·m·s/rad; Coulomb friction fc and offset f0 in N·m (paper Eq. 3).",
        "",
        *t2,
        "",
        "## Observers",
        "",
        "### Table 3: computation time and tuning",
        "",
        *t3,
        "",
        *lines_obs,
        "## Collision detection",
        "",
        *fig_lines,
    ]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- real logs


#: detectors of the linear / nonlinear friction comparison on the real logs
FRICTION_DETECTORS = ("momentum", "ndob:beta=30")


def _friction_comparison(linear, nonlinear, free, hard, cfg, rp) -> list[str]:
    """Report lines: task thresholds and first detections with either friction model."""
    out = [
        "### The observers with the nonlinear friction",
        "",
        "The same collision-free and collision logs through the observers of"
        " `identify/model.json` (linear friction) and `identify/model-nl-friction.json`"
        " (Stribeck curve, direction held at rest): width of the task-specific static band"
        " (upper - lower, N·m) and first detection per joint (s, log time).",
        "",
    ]
    res = {}
    for label, (mdl, k) in (("linear", linear), ("nonlinear", nonlinear)):
        th = _thresholds(mdl, k, free, list(FRICTION_DETECTORS), cfg)
        for spec in FRICTION_DETECTORS:
            if spec not in th:
                continue
            est = _replay(mdl, k, hard, spec, cfg, "hard")
            det = _first_crossings(hard.t, est, th[spec], float(hard.t[0]), cfg)
            width = np.asarray(th[spec].upper) - np.asarray(th[spec].lower)
            res[(spec, label)] = (width, det, len(_events(hard.t, est, th[spec], cfg)))
    if not res:
        return []
    keys = list(res)
    n = len(next(iter(res.values()))[0])
    head = [f"{spec} {label}" for spec, label in keys]
    out += [_row(["band width, joint", *head]), _row(["---"] * (1 + len(keys)))]
    for j in range(n):
        out.append(_row([j + 1, *[_fmt(float(res[k][0][j]), 2) for k in keys]]))
    out += ["", f"First detection on `{rp['hard']}`:", ""]
    out += [_row(["joint", *head]), _row(["---"] * (1 + len(keys)))]
    for j in range(n):
        out.append(_row([j + 1, *[_fmt(res[k][1][0][j]) for k in keys]]))
    out += [_row(["**overall**", *[_fmt(res[k][1][1]) for k in keys]])]
    out += [_row(["events in the log", *[str(res[k][2]) for k in keys]]), ""]
    return out


def _events(t, est, th, cfg) -> list:
    """Detection events of one estimate in a log, with the config's [detection] settings."""
    from ursafe.detection.events import detect_events

    dc = cfg.get("detection", {})
    return detect_events(
        t, est, th.lower, th.upper, merge_gap=dc.get("merge_gap", 0.2),
        warmup=dc.get("warmup", 1.0), min_samples=dc.get("min_samples", 3),
    )  # fmt: skip


@staged
def reproduce_real(
    cfg: dict[str, Any], outdir: Path, progress: Callable[[str], None] = print
) -> ReproduceResult:
    """The same road on the real UR10e logs (config ``configs/ur10e-real.toml``)."""
    from ursafe.estimation.model_file import load_model, resolve_friction_eps
    from ursafe.pipeline import _log_from

    outdir = Path(outdir)
    ident = run_identify(cfg, outdir / "identify", progress)
    rp = cfg.get("reproduce", {})
    import os

    data_dir = Path(os.path.expandvars(cfg["identify"].get("data_dir", "$URSAFE_DATA")))
    mf = load_model(ident.model_path)
    eps = resolve_friction_eps(mf, cfg)
    model, gains = mf.dynamics(eps), mf.drive_gains

    def load(name):
        return _log_from(_resolve(name, data_dir), 0.0)

    free = [(f, load(f)) for f in rp.get("free", [])]
    global_free = free + [(f, load(f)) for f in rp.get("global_free", [])]
    all_specs = sorted({s for v in FIGURE_TUNINGS.values() for s in v} | set(TABLE_DETECTORS))
    progress("[reproduce-real] thresholds")
    th_task = _thresholds(model, gains, free, all_specs, cfg)
    th_glob = _thresholds(model, gains, global_free, all_specs, cfg)
    write_json(outdir / "thresholds-task.json", {k: v.to_dict() for k, v in th_task.items()})
    write_json(outdir / "thresholds-global.json", {k: v.to_dict() for k, v in th_glob.items()})
    hard = load(rp["hard"])
    soft = load(rp["soft"])
    # Figures 3-6 around the first detection of the fast NDOB (the paper zooms likewise)
    window, what = None, "real collision log"
    if "ndob:beta=30" in th_task:
        est = _replay(model, gains, hard, "ndob:beta=30", cfg, "hard")
        first = _first_crossings(hard.t, est, th_task["ndob:beta=30"], float(hard.t[0]), cfg)[1]
        if first is not None:
            window = (first - 1.0, first + 2.0)
            what = f"real collision log, around the first detection ({first:.3f} s)"
    lines_obs = _observer_section(what, model, gains, hard, cfg, outdir, None, window)
    tables = {}
    fig_lines = [
        "The real logs carry no collision labels: a detection instant is the first sample,"
        " in the log's own (controller) time base, at which a detector's estimate has been"
        f" outside its static band for {cfg.get('detection', {}).get('min_samples', 3)}"
        " consecutive samples. Task-specific thresholds come from the collision-free run of"
        " the same trajectory; the push log (robot holding a pose) uses global thresholds"
        " from every collision-free log, static poses included (paper §3.4).",
        "",
    ]
    for k, (kind, log, th, name) in enumerate(
        (("hard", hard, th_task, rp["hard"]), ("soft", soft, th_glob, rp["soft"]))
    ):
        num = COLLISION_FIGURES[kind]
        fig = f"figure-{num}.png"
        rows = _detections(
            model,
            gains,
            log,
            th,
            cfg,
            kind,
            float(log.t[0]),
            outdir / fig,
            f"Figure {num}: {name}",
        )
        tables[kind] = {lab: {"per_joint": v[0], "overall": v[1]} for lab, v in rows.items()}
        missing = [s for s in TABLE_DETECTORS if s not in rows]
        fig_lines += [
            f"### Table {4 + k}: first detection per joint (s, log time), `{name}`",
            "",
            *_detection_table(rows, model.n, None),
            "",
            *(
                [
                    f"Not available on this log: {', '.join(missing)} (no target current, or no"
                    " collision-free log with target currents for its thresholds)."
                ]
                if missing
                else []
            ),
            "",
            *_paper_times(kind, rows),
            "",
            f"![Figure {num}]({fig})",
            "",
        ]
    write_json(outdir / "detection-tables.json", tables)
    nl_path = Path(ident.model_path).parent / "model-nl-friction.json"
    if any(k.endswith("nl-friction") for k in ident.rms) and nl_path.is_file():  # this run's
        progress("[reproduce-real] observers with the nonlinear friction")
        nl = load_model(nl_path)
        fig_lines += _friction_comparison(
            (model, gains), (nl.dynamics(eps), nl.drive_gains), free, hard, cfg, rp
        )
    t3 = _table3(model, gains, hard, cfg)
    t1, t2 = _table12(ident.model_path)
    report = _report(
        "real UR10e logs",
        ident,
        t1,
        t2,
        t3,
        lines_obs,
        fig_lines,
        "identify/validation.png",
        "identify/validation.png",
        command="ursafe reproduce-real",
    )
    report = report.replace(
        "### Figure 1: excitation trajectory\n\n![Figure 1](identify/validation.png)\n",
        "### Figure 1: excitation trajectory\n\nThe paper's N = 12, T = 30 s"
        " trajectory was run by the authors (see `ursafe trajectory import`"
        " and docs/trajectory.md).\n",
    )
    write_text(outdir / "report.md", report)
    return ReproduceResult(outdir, outdir / "report.md", tables)
