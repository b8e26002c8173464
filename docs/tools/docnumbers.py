"""Numbers quoted in the documentation, taken from the generated reports.

A number in ``docs/*.md`` that a program computes is not typed in: it is written as

    <!--n:KEY-->VALUE<!--/n-->

where ``KEY`` names a value of :func:`values`, read from the reports the reproduction
writes (``docs/results/`` by ``make results``, ``docs/results-real/`` by ``make
results-real``) or computed on the spot when that is fast (condition numbers of the
committed trajectories, base parameters). In rendered Markdown the comments are
invisible. ``python docs/tools/docnumbers.py`` rewrites every ``VALUE`` from the current
reports (``--check``: only report the stale ones, exit 1 if any); a test runs the check,
so a regenerated report that changes a number makes the documentation's test fail until
the documentation follows.

Keys (``J`` = joint 1..6):

* ``sim.*`` from ``docs/results/identify`` (the simulated UR10e, the default config),
  ``real.*`` from ``docs/results-real/identify`` (the paper's logs, configs/ur10e-real.toml):
  ``gain.J``, ``gain_ols.J``, ``gain_tls.J`` (N·m/A), ``rms.METHOD.J`` (N·m),
  ``rmsA.METHOD.J`` (A), ``rre.METHOD.J`` (%, ``rre1``: one decimal),
  ``ratio.J`` (payload signal ratio),
  ``gain_std.J`` / ``gain_std_iid.J`` (robust / iid std of the gain), ``std_ratio_min`` /
  ``_max`` (robust over iid std, the joints the data determine), ``payload_mass`` (kg),
  ``cond``
  (cond(W_b) of the identification run),
  ``ols_min_eig`` (smallest Eq. 8 eigenvalue of the OLS model over the links);
* ``truth.gain.J``: the simulated robot's drive gains (``[simulation] drive_gains``);
* ``real.th.DETECTOR.lower.J`` / ``.upper.J``: task thresholds (N·m) of
  ``docs/results-real/thresholds-task.json``; ``real.first.DETECTOR``: first detection on
  the wrist-collision log (s, log time) of ``docs/results-real/detection-tables.json``;
  ``sim.delay.KIND.DETECTOR``: detection delay (ms) after the contact of the simulated
  reproduction's hard / soft collision (``[reproduce]``, ``docs/results``);
* ``data.*``: values that need the real logs (``$URSAFE_DATA`` or ``../shared``), checked
  only where they are available: ``data.cond.paper``, cond(W_b) of the paper's N = 12,
  T = 30 s trajectory file;
* ``cond.default``, ``cond.N12T30``: cond(W_b) of the committed trajectories;
  ``base.n``, ``base.rigid``, ``base.friction``, ``base.0``: the base parameters
  (``base.rotor``: rotor inertias among them, ``base.rigid_only``: rigid-body ones,
  ``base.n+1``, ``base.R_last``: the QR's last |R_kk| kept); ``urdf.pi.NAME``
  (``Ixx1``, ``m6``): ``robot.pi_urdf`` about the link origins (six decimals),
  ``urdf.mass``: the moving mass (kg); ``model.Y_nonzero``: entries of the regressor
  nonzero at random samples, ``model.n_params``: its columns, ``model.generated_lines``:
  lines of ``ursafe/model/_generated_ur10e.py``, ``base.W_rows``: rows of the QR's W;
* ``sim.rms2.METHOD.J`` / ``real.rms2.METHOD.J``: the validation RMS with two decimals;
* ``real.fric.J.PARAM``: the nonlinear friction fitted per joint
  (``docs/results-real/identify/friction.json``): ``fv``, ``fc``, ``fs``,
  ``vs``, ``f0`` (three decimals), ``delta`` (mrad), ``eps`` (rad/s), ``rms`` and
  ``rms_linear`` (N·m, on the single-joint run it was fitted on), ``max_qd`` (rad/s, its
  fastest sample); ``real.fric.delta_min`` / ``_max`` (mrad) and ``inflation_min`` /
  ``_max`` (the std inflation factor) over the fitted joints;
  ``real.first.soft.DETECTOR``: first detection on the soft-collision log (s);
* ``sim.band.DETECTOR.min123`` / ``.max123``: the smallest / largest half-width
  max(|lower|, |upper|) over joints 1–3 of ``docs/results/thresholds.json`` (N·m), and
  ``sim.th.DETECTOR.lower.J`` / ``.upper.J`` its bounds (N·m, no decimals);
* ``sim.ndob.*`` / ``real.ndob.*``: the NDOB bounds and gain of Eq. (21) (default
  config) for the identified model of ``docs/results`` / ``docs/results-real``:
  ``xi``, ``xi_half`` (ξ/2), ``sigma2`` (``sigma2_2``: two decimals), ``y`` (the default
  β; ``y1``: one decimal), ``y5`` (β = 5);
* ``arm.ARM.mass`` (moving mass, kg), ``.a2`` / ``.a3`` (m), ``.effort`` (N·m),
  ``.velocity`` (°/s) from ``configs/ARM.urdf``; ``arm.ARM.payload``: the drive-gain
  payload (kg, ``[identify] payload_mass`` of ``configs/ARM.toml``);
* ``default.friction_fit.FIELD``, ``default.kalman_tuning.FIELD``: the defaults of
  ``ursafe.estimation.friction.FitSettings`` and
  ``ursafe.observers.tuning.segments.KalmanTuningSettings``;
* ``cfg.SECTION.KEY``: a default of ``configs/ur10e.toml`` (``cfg.observers.ndob.beta``);
  a list is written comma-separated, ``cfg.SECTION.KEY.J`` is its J-th element (1-based).
  A changed default fails the documentation test until the documentation follows;
  ``cfg.SECTION.KEY.pct``: a fraction as a percentage;
* ``traj.NAME.*``: from the committed ``trajectories/NAME.json`` (:func:`_trajectory_values`);
  ``urdf.d1`` … and the tables ``urdf.joints`` / ``urdf.inertials``: ``configs/ur10e.urdf``;
  ``pc_over_ols_pct``: the validation RMS of ``pc`` against ``ols`` (both reproductions);
* ``cv.*``: the leave-one-run-out cross-validation, ``docs/crossval/crossval.json``
  (:func:`_crossval_values`); ``code.*``: constants of the code (:func:`_code_constants`).

**Generated tables.** A whole table is written as

    <!--t:NAME-->
    | generated | table |
    <!--/t-->

and rewritten like a mark (:func:`tables`).

**One-off measurements** (minutes to half an hour, not part of ``make results``):
``docs/measurements/NAME.json`` is the JSON a program wrote; ``python docs/tools/docnumbers.py
--measure NAME`` reruns it (:data:`MEASURE`), then the plain command updates the
documents. Their keys: ``fa.*`` / ``fa10.*`` (``benchmarks/false_alarm_check.py``, without
and with 10 phases), ``campaign.*`` / ``iso.*`` / ``bp.*`` (``ursafe evaluate``: the default
campaign, the isolation campaign, the band-pass scan; ``bp.band.LABEL.J``: its thresholds'
half-widths), ``arms.*`` (:func:`measure_arms`), ``fr.*`` (:func:`measure_friction`, the real
logs), ``tune.*`` (:func:`measure_tuning`, the real logs), ``fc.*`` and the table
``fc.table`` (:func:`ursafe.workflows.field_conditions.measure_field_conditions`),
``fac.*`` and ``fac.table`` (:func:`ursafe.workflows.field_conditions.
false_alarm_under_conditions`).

**Typed-in numbers.** :func:`unmarked` lists the measured-looking numbers of a document
(decimals, percentages, factors, fractions) that are neither marks, in generated tables,
references (§3.2, Eq. 21), in a sentence quoting the paper or a table column headed
"paper", nor in :data:`ALLOWED` (each
entry with its reason); the documentation test fails on them.
"""

from __future__ import annotations

import json
import math
import re
import sys
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
#: ``<!--n:KEY-->VALUE<!--/n-->``
MARK = re.compile(r"<!--n:([A-Za-z0-9_.:=,\[\]+-]+)-->(.*?)<!--/n-->")


def _read(path: Path) -> Any:
    return json.loads(path.read_text())


def _num(x: float, digits: int) -> str:
    """``x`` with ``digits`` decimals, a typographic minus, no negative zero."""
    text = f"{x:.{digits}f}"
    if float(text) == 0:
        text = text.lstrip("-")
    return text.replace("-", "−")


def _fmt(x: Any) -> str:
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, float):
        return re.sub(r"e([+-])0*(\d)", r"e\1\2", f"{x:g}").replace("e+", "e")
    if isinstance(x, (list, tuple)):
        return ", ".join(_fmt(v) for v in x)
    return str(x)


@cache
def _code_defaults() -> dict[str, str]:
    """``default.friction_fit.FIELD`` / ``default.kalman_tuning.FIELD``: the defaults of
    the settings dataclasses (the command-line defaults of ``ursafe friction`` and
    ``ursafe tune kalman``)."""
    import dataclasses

    from ursafe.estimation.friction import FitSettings
    from ursafe.observers.tuning.segments import KalmanTuningSettings

    out: dict[str, str] = {}
    for name, cls in (("friction_fit", FitSettings), ("kalman_tuning", KalmanTuningSettings)):
        for f in dataclasses.fields(cls):
            if f.default is not dataclasses.MISSING and f.default is not None:
                out[f"default.{name}.{f.name}"] = _fmt(f.default)
    return out


def config_values(path: Path | None = None) -> dict[str, str]:
    """``cfg.SECTION.KEY`` (and ``.J`` for list elements): defaults of configs/ur10e.toml
    (or of ``path``)."""
    import tomllib

    out: dict[str, str] = {}

    def walk(prefix: str, node: Any) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(f"{prefix}.{k}", v)
        elif isinstance(node, list):
            out[prefix] = ", ".join(_fmt(x) for x in node)
            for j, x in enumerate(node, 1):
                out[f"{prefix}.{j}"] = _fmt(x)
        else:
            out[prefix] = _fmt(node)
            if isinstance(node, float):
                out[f"{prefix}.pct"] = _fmt(round(100 * node, 10))

    walk("cfg", tomllib.loads((path or ROOT / "configs" / "ur10e.toml").read_text()))
    return out


def _identify_values(prefix: str, folder: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    d = folder / "identify"
    if not (d / "gains.json").is_file():
        return out
    g = _read(d / "gains.json")
    for j, k in enumerate(g["drive_gains"], 1):
        out[f"{prefix}.gain.{j}"] = f"{k:.2f}"
    for m in ("ols", "tls"):
        for j, k in enumerate(g["methods"][m], 1):
            out[f"{prefix}.gain_{m}.{j}"] = f"{k:.2f}"
    v = _read(d / "validation.json")
    for m, rms in v["rms"].items():
        for j, x in enumerate(rms, 1):
            out[f"{prefix}.rms.{m}.{j}"] = f"{x:.3f}"
    for m, rms in (v.get("rms_current") or {}).items():
        for j, x in enumerate(rms, 1):
            out[f"{prefix}.rmsA.{m}.{j}"] = f"{x:.3f}"
    for m, rre in v["rre"].items():
        for j, x in enumerate(rre, 1):
            out[f"{prefix}.rre.{m}.{j}"] = f"{x:.0f}"
            out[f"{prefix}.rre1.{m}.{j}"] = f"{x:.1f}"
    for j, x in enumerate(g.get("payload_signal_ratio", []), 1):
        out[f"{prefix}.ratio.{j}"] = f"{x:.1f}"
    for key in ("drive_gains_std", "drive_gains_std_iid"):
        for j, x in enumerate(g.get(key) or [], 1):
            out[f"{prefix}.gain_{key[12:] or 'std'}.{j}"] = f"{x:.2f}"
    if g.get("payload_mass") is not None:
        out[f"{prefix}.payload_mass"] = _fmt(float(g["payload_mass"]))
    robust, iid = g.get("drive_gains_std") or [], g.get("drive_gains_std_iid") or []
    src = g.get("drive_gains_source") or ["data"] * len(robust)
    std_ratio = [a / b for a, b, s in zip(robust, iid, src, strict=False) if s == "data" and b > 0]
    if std_ratio:
        out[f"{prefix}.std_ratio_min"] = f"{min(std_ratio):.0f}"
        out[f"{prefix}.std_ratio_max"] = f"{max(std_ratio):.0f}"
    for m, rms in v["rms"].items():
        for j, x in enumerate(rms, 1):
            out[f"{prefix}.rms2.{m}.{j}"] = f"{x:.2f}"
    nl = d / "friction.json"  # the single-joint runs' nonlinear friction, per joint
    if nl.is_file():
        fm = {"joints": _read(nl)}
        for row in fm.get("joints", []):
            j = row["joint"]
            for name in ("fv", "fc", "fs", "vs", "f0"):
                out[f"{prefix}.fric.{j}.{name}"] = _num(row[name], 3)
            out[f"{prefix}.fric.{j}.delta"] = _num(1000 * row["delta"], 3)
            out[f"{prefix}.fric.{j}.eps"] = _num(row["eps"], 4)
            diag = row.get("diagnostics") or {}
            for name in ("rms", "rms_linear"):
                if name in diag:
                    out[f"{prefix}.fric.{j}.{name}"] = _num(diag[name], 3)
            if "max_abs_qd" in diag:
                out[f"{prefix}.fric.{j}.max_qd"] = f"{diag['max_abs_qd']:.1f}"
        rows = [r for r in fm.get("joints", []) if r.get("fitted")]
        if rows:
            delta = [1000 * r["delta"] for r in rows]
            infl = [(r.get("diagnostics") or {}).get("std_inflation") for r in rows]
            out[f"{prefix}.fric.delta_min"] = f"{min(delta):.1f}"
            out[f"{prefix}.fric.delta_max"] = f"{max(delta):.1f}"
            if all(x is not None for x in infl):
                out[f"{prefix}.fric.inflation_min"] = f"{min(infl):.0f}"
                out[f"{prefix}.fric.inflation_max"] = f"{max(infl):.0f}"
    out[f"{prefix}.cond"] = f"{_read(d / 'model.json')['cond']:.0f}"
    ols = _read(d / "model-ols.json")
    eig = min(float(c["min_eig_eq8"]) for c in ols["consistency"])
    out[f"{prefix}.ols_min_eig"] = f"{eig:.1f}".replace("-", "−")
    return out


def _real_detection_values(folder: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    th_path = folder / "thresholds-task.json"
    if th_path.is_file():
        for det, th in _read(th_path).items():
            for side in ("lower", "upper"):
                for j, x in enumerate(th[side], 1):
                    out[f"real.th.{det}.{side}.{j}"] = f"{x:.2f}"
    tab_path = folder / "detection-tables.json"
    if tab_path.is_file():
        tables = _read(tab_path)
        for det, row in tables["hard"].items():
            if row["overall"] is not None:
                out[f"real.first.{det}"] = f"{row['overall']:.3f}"
        for det, row in tables.get("soft", {}).items():
            if row["overall"] is not None:
                out[f"real.first.soft.{det}"] = f"{row['overall']:.3f}"
    return out


def _sim_threshold_values(folder: Path) -> dict[str, str]:
    """Half-widths of the simulated reproduction's threshold bands (N·m)."""
    path = folder / "thresholds.json"
    if not path.is_file():
        return {}
    out: dict[str, str] = {}
    for det, th in _read(path).items():
        if not isinstance(th, dict) or "upper" not in th:
            continue
        band = [max(abs(lo), abs(up)) for lo, up in zip(th["lower"], th["upper"], strict=True)]
        out[f"sim.band.{det}.min123"] = f"{min(band[:3]):.1f}"
        out[f"sim.band.{det}.max123"] = f"{max(band[:3]):.1f}"
        for side in ("lower", "upper"):
            for j, x in enumerate(th[side], 1):
                out[f"sim.th.{det}.{side}.{j}"] = _num(x, 0)
    return out


def _sim_detection_values(folder: Path) -> dict[str, str]:
    """Detection delays (ms) of the simulated reproduction, from its contact times."""
    from ursafe.config import load_config
    from ursafe.experiment.collisions import parse_collision

    out: dict[str, str] = {}
    tab_path = folder / "detection-tables.json"
    if not tab_path.is_file():
        return out
    rp = load_config().get("reproduce", {})
    tables = _read(tab_path)
    for kind in ("hard", "soft"):
        t_on = parse_collision(rp[f"{kind}_collision"]).t
        for det, row in tables.get(kind, {}).items():
            if row["overall"] is not None:
                out[f"sim.delay.{kind}.{det}"] = f"{1000 * (row['overall'] - t_on):.0f}"
    return out


@cache
def _computed() -> dict[str, str]:
    """Values computed on the spot (a few seconds): trajectories and base parameters."""
    import numpy as np

    from ursafe.config import TRAJECTORY_DIR, load_config
    from ursafe.model import load_robot
    from ursafe.settings import Settings
    from ursafe.trajectory import load_trajectory
    from ursafe.trajectory.optimize import COND_DT, base_model_from_config, condition_number

    cfg = load_config()
    out = {f"truth.gain.{j}": f"{k:.2f}" for j, k in enumerate(cfg["simulation"]["drive_gains"], 1)}
    regressor, _ = base_model_from_config(Settings.from_config(cfg).model)
    dt = float(cfg["trajectory"].get("grid_dt", COND_DT))
    for name in ("default", "N12T30"):
        traj = load_trajectory(TRAJECTORY_DIR / f"{name}.json")
        out[f"cond.{name}"] = f"{condition_number(regressor, traj, dt):.1f}"
    mc = cfg["model"]
    base = load_robot().base(mc.get("base_seed", 0), mc.get("base_samples", 50))
    out["base.n"] = str(base.n_base)
    out["base.rigid"] = str(base.n_base_rigid)
    out["base.friction"] = str(base.n_base - base.n_base_rigid)
    out["base.0"] = base.names[0]
    out["base.n+1"] = str(base.n_base + 1)
    out["base.rotor"] = str(sum(bool(re.fullmatch(r"J\d+", n)) for n in base.names))
    out["base.rigid_only"] = str(base.n_base_rigid - int(out["base.rotor"]))
    sv = base.singular_values
    out["base.R_last"] = f"{sv[base.n_base - 1]:.2f}"
    robot = load_robot()
    pi = np.asarray(robot.pi_urdf, dtype=float)
    names = robot.param_names
    for k, name in enumerate(names):
        if k < 14 * robot.n:
            out[f"urdf.pi.{name}"] = _short(pi[k])
    mass = sum(pi[k] for k, n in enumerate(names) if re.fullmatch(r"m\d+", n))
    out["urdf.mass"] = f"{mass:.3f}"
    rng = np.random.default_rng(0)
    nonzero = np.zeros((robot.n, len(names)), dtype=bool)
    for _ in range(3):
        q, qd, qdd = (rng.uniform(-2, 2, (1, robot.n)) for _ in range(3))
        nonzero |= robot.regressor(q, qd, qdd)[0] != 0
    out["model.Y_nonzero"] = str(int(nonzero.sum()))
    out["model.n_params"] = str(len(names))
    gen = ROOT / "ursafe" / "model" / "_generated_ur10e.py"
    out["model.generated_lines"] = str(len(gen.read_text().splitlines()))
    out["base.W_rows"] = str(robot.n * int(mc.get("base_samples", 50)))
    return out


def _short(x: float) -> str:
    """Six decimals without trailing zeros, a typographic minus (the URDF tables)."""
    text = f"{x:.6f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text.replace("-", "−")


@cache
def _ndob_values(prefix: str, folder: Path) -> dict[str, str]:
    """NDOB bounds and gains (Eq. 21, default config) of a reproduction's identified model."""
    path = folder / "identify" / "model.json"
    if not path.is_file():
        return {}
    from ursafe.config import load_config
    from ursafe.estimation.model_file import load_model
    from ursafe.observers.ndob_gain import ndob_bounds, ndob_gain

    cfg = load_config()
    lim, ndob = cfg["trajectory"], cfg["observers"]["ndob"]
    dyn = load_model(path).dynamics()
    xi, s2 = ndob_bounds(
        dyn, lim["q_min"], lim["q_max"], lim["qd_max"],
        samples=int(ndob["bound_samples"]), seed=int(ndob["bound_seed"]),
    )  # fmt: skip
    y = ndob_gain(float(ndob["beta"]), xi, s2)
    return {
        f"{prefix}.ndob.xi": f"{xi:.1f}",
        f"{prefix}.ndob.xi_half": f"{xi / 2:.1f}",
        f"{prefix}.ndob.sigma2": f"{s2:.1f}",
        f"{prefix}.ndob.sigma2_2": f"{s2:.2f}",
        f"{prefix}.ndob.y": f"{y:.0f}",
        f"{prefix}.ndob.y1": f"{y:.1f}",
        f"{prefix}.ndob.y5": f"{ndob_gain(5.0, xi, s2):.0f}",
    }


@cache
def _arm_values() -> dict[str, str]:
    """The supported arms' URDF figures and drive-gain payloads (configs/ARM.*)."""
    import tomllib

    import numpy as np

    from ursafe.model.urdf import load_urdf

    out: dict[str, str] = {}
    base = tomllib.loads((ROOT / "configs" / "ur10e.toml").read_text())
    for urdf in sorted((ROOT / "configs").glob("ur*.urdf")):
        arm = urdf.stem
        chain = load_urdf(urdf)
        mass = sum(i.mass for i in chain.inertials if i is not None)
        out[f"arm.{arm}.mass"] = f"{mass:.1f}"
        out[f"arm.{arm}.a2"] = f"{abs(chain.joints[2].p[0]):.3f}"
        out[f"arm.{arm}.a3"] = f"{abs(chain.joints[3].p[0]):.3f}"
        out[f"arm.{arm}.effort"] = " ".join(f"{j.effort:g}" for j in chain.joints)
        out[f"arm.{arm}.velocity"] = " ".join(f"{np.degrees(j.velocity):.0f}" for j in chain.joints)
        toml = ROOT / "configs" / f"{arm}.toml"
        own = tomllib.loads(toml.read_text()) if toml.is_file() else {}
        payload = own.get("identify", {}).get("payload_mass", base["identify"]["payload_mass"])
        out[f"arm.{arm}.payload"] = _fmt(payload)
    return out


def data_dir() -> Path | None:
    """The real UR10e logs: ``$URSAFE_DATA``, ``$URSAFE_SHARED/data/ur10e-real`` or
    ``../shared/data/ur10e-real`` beside the project; ``None`` when absent."""
    import os

    cands = [os.environ.get("URSAFE_DATA")]
    if os.environ.get("URSAFE_SHARED"):
        cands.append(str(Path(os.environ["URSAFE_SHARED"]) / "data" / "ur10e-real"))
    cands.append(str(ROOT.parent / "shared" / "data" / "ur10e-real"))
    for c in cands:
        if c and (Path(c) / "trajectories").is_dir():
            return Path(c)
    return None


@cache
def _data_values() -> dict[str, str]:
    d = data_dir()
    mat = d / "trajectories" / "ptrnSrch_N12T30QR.mat" if d else None
    if mat is None or not mat.is_file():
        return {}
    from ursafe.config import load_config
    from ursafe.settings import Settings
    from ursafe.trajectory.fileformat import import_mat
    from ursafe.trajectory.limits import Limits
    from ursafe.trajectory.optimize import COND_DT, base_model_from_config, condition_number

    cfg = load_config()
    sec = cfg["trajectory"]
    traj = import_mat(mat, default_limits=Limits.from_mapping(sec, where="[trajectory]"))
    regressor, _ = base_model_from_config(Settings.from_config(cfg).model)
    cond = condition_number(regressor, traj, float(sec.get("grid_dt", COND_DT)))
    return {"data.cond.paper": f"{cond:.1f}", "data.cond.paper2": f"{cond:.2f}"}


# -- One-off measurements: docs/measurements/*.json, written by the programs ------------

MEASUREMENTS = DOCS / "measurements"
#: ``<!--t:NAME-->`` newline, a generated Markdown table, ``<!--/t-->``
TABLE = re.compile(r"<!--t:([A-Za-z0-9_.-]+)-->\n(.*?)<!--/t-->", re.S)
#: the false-alarm check's bounds, as keys spell them
_BOUNDS = {"1/10min": "10min", "1/h": "1h", "1/10h": "10h", "margin rule": "margin"}


def _sig(x: float | None, digits: int = 2) -> str:
    """``x`` with ``digits`` significant digits in fixed notation (typographic minus)."""
    if x is None:
        return "–"
    if x == 0:
        return "0"
    from math import floor, log10

    decimals = max(0, digits - 1 - floor(log10(abs(x))))
    return _num(round(x, decimals), decimals)


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _table(head: list[str], rows: list[list[str]]) -> str:
    return "\n".join([_row(head), _row(["---"] * len(head)), *map(_row, rows)]) + "\n"


def _detector_name(label: str) -> str:
    return "`ndob` (β = 30)" if label == "ndob" else f"`{label}`"


def _false_alarm(prefix: str, path: Path) -> tuple[dict[str, str], dict[str, str]]:
    """Values and tables of ``benchmarks/false_alarm_check.py``'s JSON output."""
    if not path.is_file():
        return {}, {}
    d = _read(path)
    s = d["settings"]
    out = {
        f"{prefix}.runs": str(s["check_runs"]),
        f"{prefix}.hours": f"{s['check_hours']:.1f}",
        f"{prefix}.run_min": _fmt(s["run_periods"] * s["period"] / 60),
        f"{prefix}.calib_periods": str(s["calib_periods"]),
        f"{prefix}.period": _fmt(s["period"]),
        f"{prefix}.phases": str(s.get("phases", 1)),
    }
    rows = []
    for r in d["rows"]:
        b = _BOUNDS[r["bounds"]]
        key = f"{prefix}.{r['detector']}.{b}"
        out[f"{key}.events"] = str(r["events"])
        out[f"{key}.measured"] = _sig(r["measured_per_hour"], 3)
        if r["events"]:
            out[f"{key}.per_event_h"] = f"{r['hours'] / r['events']:.0f}"
        if r["ratio"] is not None:
            out[f"{key}.ratio"] = _sig(r["ratio"], 2)
        fit = "–"
        if r.get("ci90_per_hour"):
            lo, hi = r["ci90_per_hour"]
            fit = f"{_sig(lo)}–{_sig(hi)} /h"
        lo, hi = r["measured_ci90_per_hour"]
        measured = f"{_sig(r['measured_per_hour'], 3)} ({_sig(lo)}–{_sig(hi)})"
        ratio = "–" if r["ratio"] is None else _sig(r["ratio"], 2)
        if r["ratio"] is not None and r["asserted"]:
            ratio = f"**{ratio}**"
        elif r["ratio"] is not None:
            ratio += " (reported)"
        stated = "margin rule" if b == "margin" else r["bounds"].replace("1/10min", "1/10 min")
        stated = stated.replace("1/10h", "1/10 h")
        rows.append([_detector_name(r["detector"]), stated, fit, str(r["events"]), measured, ratio])
    head = ["detector", "stated", "fit: 90 % interval", f"events in {out[f'{prefix}.hours']} h",
            "measured /h (90 % Poisson)", "measured / stated"]  # fmt: skip
    tables = {f"{prefix}.rates": _table(head, rows)}
    cols = [(b, det) for b in _BOUNDS for det in s["detectors"]]
    head = ["collision"] + [
        f"β = {det.split('=')[1] if '=' in det else 30} @ {b.replace('1/10', '1/10 ')}"
        for b, det in cols
    ]
    rows = []
    for c in d["collisions"]:
        spec = ",".join(c["spec"].split(",")[:3]) + ",…"
        cells = [c["delay_ms"].get(b, {}).get(det) for b, det in cols]
        rows.append([f"`{spec}`", *("–" if x is None else f"{x:.0f}" for x in cells)])
    tables[f"{prefix}.delays"] = _table(head, rows)
    return out, tables


def _campaign(prefix: str, path: Path) -> tuple[dict[str, str], dict[str, str]]:
    """Values and tables of an ``ursafe evaluate`` ``summary.json``."""
    if not path.is_file():
        return {}, {}
    d = _read(path)
    s = d["settings"]
    out = {f"{prefix}.collisions": str(s["collisions"]), f"{prefix}.seed": str(s["seed"])}
    out[f"{prefix}.recovery"] = _fmt(s["recovery"])
    rows_det, rows_iso = [], []
    for label in d["labels"]:
        st = d["stats"][label]
        a, h, so = st["all"], st["hard"], st["soft"]
        for part, x in (("all", a), ("hard", h), ("soft", so)):
            out[f"{prefix}.{label}.{part}.detected"] = str(x["detected"])
            out[f"{prefix}.{label}.{part}.n"] = str(x["n"])
            out[f"{prefix}.{label}.{part}.rate"] = f"{x['rate']:.3f}"
            if x.get("delay_median_ms") is not None:
                out[f"{prefix}.{label}.{part}.median"] = f"{x['delay_median_ms']:.0f}"
        fp = d["false_positives"][label]
        rows_det.append([
            label, f"{a['detected']}/{a['n']}", f"{h['rate']:.3f}", f"{so['rate']:.3f}",
            f"{h['delay_median_ms']:.0f} / {h['delay_mean_ms']:.0f}",
            f"{so['delay_median_ms']:.0f} / {so['delay_mean_ms']:.0f}",
            str(fp["free_run_events"] + fp["collision_run_events"]),
            f"{fp['per_hour']:.1f}", str(fp["late_events"]),
        ])  # fmt: skip
        out[f"{prefix}.fp_hours"] = f"{fp['hours']:.2f}"
        out[f"{prefix}.fp_upper95"] = f"{-math.log(0.05) / fp['hours']:.0f}"
        out[f"{prefix}.{label}.fp"] = str(fp["free_run_events"] + fp["collision_run_events"])
        out[f"{prefix}.{label}.late"] = str(fp["late_events"])
        out[f"{prefix}.{label}.fp_free"] = str(fp["free_run_events"])
        out[f"{prefix}.{label}.fp_runs"] = str(fp["collision_run_events"])
        missed = [c["peak_tau_ext"] for c in d["collisions"] if c["delay"][label] is None]
        if missed:
            out[f"{prefix}.{label}.missed_max_tau"] = f"{max(missed):.0f}"
            out[f"{prefix}.{label}.missed_median_tau"] = f"{sorted(missed)[len(missed) // 2]:.0f}"
        out[f"{prefix}.fp_minutes"] = f"{60 * fp['hours']:.1f}"
        ident = st.get("identification")
        if ident:
            fs, fh = ident["force_soft"], ident["force_hard"]

            def ratio(f: dict[str, Any]) -> str:
                if f.get("ratio_median") is None:
                    return "–"
                return f"{f['ratio_median']:.2f} ({f['ratio_min']:.2f}–{f['ratio_max']:.2f})"

            right = f"{ident['isolation_correct']}/{ident['isolation_scored']}"
            out[f"{prefix}.{label}.iso_right"] = str(ident["isolation_correct"])
            out[f"{prefix}.{label}.iso_scored"] = str(ident["isolation_scored"])
            if ident["isolation_rate"] is not None:
                out[f"{prefix}.{label}.iso_rate"] = f"{100 * ident['isolation_rate']:.1f}"
            if fh.get("ratio_median") is not None:
                out[f"{prefix}.{label}.hard_ratio"] = f"{fh['ratio_median']:.2f}"
            ft = ident.get("force_soft_true_point", {"n": 0, "within_15pct": 0})
            fe = ident.get("force_soft_point_error", {"n": 0, "within_15pct": 0})
            rows_iso.append([
                _detector_name(label) if "+" not in label else f"`{label}` (dual)",
                f"{right} ({100 * ident['isolation_rate']:.1f} %)",
                str(ident["isolation_excluded"]), ratio(fs), f"{fs['within_15pct']}/{fs['n']}",
                f"{ratio(ft)}, {ft['within_15pct']}/{ft['n']}",
                f"{ratio(fe)}, {fe['within_15pct']}/{fe['n']}", ratio(fh),
            ])  # fmt: skip
    fps = [(lab, fp) for lab, fp in d["false_positives"].items() if lab in d["labels"]]
    listed = [f"`{lab}` {fp['free_run_events'] + fp['collision_run_events']}" for lab, fp in fps
              if fp["free_run_events"] + fp["collision_run_events"]]  # fmt: skip
    out[f"{prefix}.fp_list"] = ", ".join(listed) or "none"
    runs = d["runs"]
    out[f"{prefix}.hard"] = str(sum(c["kind"] == "hard" for c in d["collisions"]))
    out[f"{prefix}.soft"] = str(sum(c["kind"] == "soft" for c in d["collisions"]))
    out[f"{prefix}.collision_runs"] = str(sum(r["role"] == "collision" for r in runs))
    out[f"{prefix}.free_runs"] = str(sum(r["role"] != "collision" for r in runs))
    out[f"{prefix}.runs"] = str(len(runs))
    n_coll = sum(r["role"] == "collision" for r in runs)
    out[f"{prefix}.per_run"] = f"{len(d['collisions']) / n_coll:.1f}" if n_coll else "–"
    out[f"{prefix}.motion_s"] = f"{sum(r['duration'] for r in runs):.0f}"
    pairs, p_vals = _paired(prefix, d)
    out.update(p_vals)
    head = ["detector", "detected", "hard rate", "soft rate", "hard delay median / mean (ms)",
            "soft delay median / mean (ms)", "false pos.", "FP/h", "late"]  # fmt: skip
    tables = {f"{prefix}.detection": _table(head, rows_det)}
    if pairs:
        head = ["detector", "hard: faster / equal / slower, mean Δ",
                "soft: faster / equal / slower, mean Δ",
                "detected only by it / only by momentum"]  # fmt: skip
        tables[f"{prefix}.paired"] = _table(head, pairs)
    if rows_iso:
        head = ["detector", "isolation right (not excluded)", "excluded",
                "soft, last link / tool0: est. / true peak force, median (min–max)",
                "within 15 %", "the same, true contact point given; within 15 %",
                "true torque at the assumed point; within 15 %",
                "hard: ratio median (min–max)"]  # fmt: skip
        tables[f"{prefix}.isolation"] = _table(head, rows_iso)
    return out, tables


def _paired(
    prefix: str, d: dict[str, Any], ref: str = "momentum"
) -> tuple[list[list[str]], dict[str, str]]:
    """Each detector against ``ref`` over the collisions both detect: faster / equal /
    slower (by more than half a sample), the mean delay difference, and the collisions
    only one of the two detects."""
    if ref not in d["labels"]:
        return [], {}
    out: dict[str, str] = {}
    rows = []
    for label in sorted(d["labels"], key=lambda x: ("+" not in x, x), reverse=False):
        if label == ref:
            continue
        cells, only = [], []
        for kind in ("hard", "soft"):
            cs = [c for c in d["collisions"] if c["kind"] == kind]
            both = [c for c in cs if c["delay"][label] is not None and c["delay"][ref] is not None]
            diff = [1000 * (c["delay"][label] - c["delay"][ref]) for c in both]
            faster = sum(x < -1e-6 for x in diff)
            slower = sum(x > 1e-6 for x in diff)
            mean = sum(diff) / len(diff) if diff else 0.0
            key = f"{prefix}.pair.{label}.{kind}"
            out[f"{key}.faster"], out[f"{key}.slower"] = str(faster), str(slower)
            out[f"{key}.equal"], out[f"{key}.both"] = (
                str(len(diff) - faster - slower),
                str(len(diff)),
            )
            own = sum(c["delay"][label] is not None and c["delay"][ref] is None for c in cs)
            theirs = sum(c["delay"][label] is None and c["delay"][ref] is not None for c in cs)
            out[f"{key}.notslower"] = str(len(diff) - slower)
            out[f"{key}.only"], out[f"{key}.only_ref"] = str(own), str(theirs)
            out[f"{key}.mean"] = _signed(mean)
            cells.append(f"{faster} / {len(diff) - faster - slower} / {slower}, {_signed(mean)} ms")
            only.append(f"{kind} {own} / {theirs}")
        rows.append([label, *cells, ", ".join(only)])
    return rows, out


def _signed(x: float) -> str:
    """A delay difference (ms) with its sign: one decimal below 10 ms, none above."""
    text = f"{abs(x):.1f}" if abs(x) < 9.95 else f"{abs(x):.0f}"
    if float(text) == 0:
        return text
    return ("+" if x > 0 else "−") + text


def _threshold_widths(prefix: str, path: Path) -> dict[str, str]:
    """``PREFIX.LABEL.J``: the half-width max(|lower|, |upper|) of joint J's band (N·m, two
    significant digits) in a thresholds file kept from a measurement."""
    if not path.is_file():
        return {}
    out = {}
    for label, th in _read(path)["detectors"].items():
        for j, (lo, up) in enumerate(zip(th["lower"], th["upper"], strict=True), 1):
            out[f"{prefix}.{label}.{j}"] = _sig(max(abs(lo), abs(up)), 2)
    return out


def _pc_vs_ols(*folders: Path) -> dict[str, str]:
    """``pc_over_ols_pct``: how much larger (%) the validation RMS of the ``pc`` model is
    than the ``ols`` model's, at most, over the joints of both reproductions."""
    worst = None
    for folder in folders:
        path = folder / "identify" / "validation.json"
        if path.is_file():
            rms = _read(path)["rms"]
            for a, b in zip(rms["pc"], rms["ols"], strict=True):
                x = 100 * (a - b) / b
                worst = x if worst is None else max(worst, x)
    return {} if worst is None else {"pc_over_ols_pct": f"{worst:.0f}"}


def _crossval_values(folder: Path) -> dict[str, str]:
    """``cv.*`` from the committed ``docs/crossval/crossval.json`` (``ursafe crossval`` on
    the real logs): ``cv.target``; ``cv.worst.MODEL`` (the largest ratio of any joint
    and evaluated run, two decimals) and ``cv.worst.MODEL.joint``;
    ``cv.ratio.SET.MODEL.J`` (two decimals) and ``cv.rmsA.SET.MODEL.J`` (A, three
    decimals; ``MODEL`` also ``published``), ``SET`` ``held-out`` or ``validation`` (the
    pooled rows)."""
    path = folder / "crossval.json"
    if not path.is_file():
        return {}
    d = _read(path)
    out = {"cv.target": _fmt(float(d["target"]))}
    for model, w in (d.get("worst") or {}).items():
        out[f"cv.worst.{model}"] = _num(float(w["ratio"]), 2)
        out[f"cv.worst.{model}.joint"] = str(w["joint"])
    for kind, key, digits in (("ratio", "pooled_ratio", 2), ("rmsA", "pooled_rms_current", 3)):
        for part, models in d[key].items():
            for model, row in models.items():
                for j, x in enumerate(row, 1):
                    out[f"cv.{kind}.{part}.{model}.{j}"] = _num(x, digits)
    return out


def _code_constants() -> dict[str, str]:
    """``code.*``: constants of the code that the documentation states (a changed
    constant fails the documentation test until the documentation follows):
    ``code.transition.eps_min`` / ``eps_max`` (rad/s), ``vs_min_pct`` / ``vs_max_pct``,
    ``min_gain_pct`` (``ursafe.estimation.transition``), ``code.drive_gains.max_rel_std_pct``
    and ``max_method_spread_pct`` (``ursafe.estimation.drive_gains``' warnings)."""
    from ursafe.estimation import drive_gains, transition

    def pct(x: float) -> str:
        return _fmt(round(100 * x, 10))

    from ursafe.detection import drift, engine, envelope

    return {
        "code.envelope.position_slack": _fmt(envelope.POSITION_SLACK),
        "code.envelope.velocity_slack_pct": pct(envelope.VELOCITY_SLACK),
        "code.envelope.rate_slack_pct": pct(envelope.RATE_SLACK),
        "code.detection.noise_slack": _fmt(engine.NOISE_SLACK),
        "code.drift.shrink": _fmt(drift.SHRINK),
        "code.transition.eps_min": _fmt(min(transition.EPS_GRID)),
        "code.transition.eps_max": _fmt(round(max(transition.EPS_GRID), 10)),
        "code.transition.vs_min_pct": pct(min(transition.VS_FRACTIONS)),
        "code.transition.vs_max_pct": pct(max(transition.VS_FRACTIONS)),
        "code.transition.min_gain_pct": pct(transition.MIN_GAIN),
        "code.drive_gains.max_rel_std_pct": pct(drive_gains.MAX_REL_STD),
        "code.drive_gains.max_method_spread_pct": pct(drive_gains.MAX_METHOD_SPREAD),
    }


@cache
def _trajectory_values() -> dict[str, str]:
    """``traj.NAME.*`` from the committed ``trajectories/NAME.json`` (written by
    ``ursafe trajectory optimize``): ``cond`` (two decimals), ``qd_ratio`` /
    ``qdd_ratio`` (the largest max |q̇| / limit, max |q̈| / limit of the check),
    ``minutes`` (the optimisation's wall time), ``start_cond_min`` / ``_max`` and
    ``start_s_min`` / ``_max`` over its seeded starts."""
    out: dict[str, str] = {}
    for path in sorted((ROOT / "trajectories").glob("*.json")):
        d = _read(path)
        key = f"traj.{path.stem}"
        out[f"{key}.cond"] = f"{d['cond']:.2f}"
        check = d.get("check") or {}
        for name in ("qd", "qdd"):
            if check.get(f"max_{name}_ratio"):
                out[f"{key}.{name}_ratio"] = f"{max(check[f'max_{name}_ratio']):.3f}"
        prov = d.get("provenance") or {}
        if prov.get("wall_time_s"):
            out[f"{key}.minutes"] = f"{prov['wall_time_s'] / 60:.1f}"
        starts = prov.get("starts") or []
        if starts:
            conds = [x["cond"] for x in starts]
            secs = [x["wall_time_s"] for x in starts]
            out[f"{key}.starts"] = str(len(starts))
            out[f"{key}.start_cond_min"] = f"{min(conds):.1f}"
            out[f"{key}.start_cond_max"] = f"{max(conds):.1f}"
            out[f"{key}.start_s_min"] = f"{min(secs):.0f}"
            out[f"{key}.start_s_max"] = f"{max(secs):.0f}"
    return out


_INERTIA = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _angle(x: float) -> str:
    """An angle of the URDF (rad): a multiple of π/2 as ``π/2``, ``−π``, …; else its value."""
    import math

    k = x / (math.pi / 2)
    if abs(k - round(k)) > 1e-9:
        return _short(x)
    k = round(k)
    text = {0: "0", 1: "π/2", 2: "π", 3: "3π/2", 4: "2π"}.get(abs(k), f"{abs(k)}π/2")
    return text if k >= 0 else "−" + text


def _urdf_number(text: str) -> str:
    """A length, mass or inertia as the URDF writes it, trailing zeros dropped."""
    x = float(text)
    return "0" if x == 0 else text.strip().removesuffix(".0").replace("-", "−")


@cache
def _urdf_tables() -> dict[str, str]:
    """``t:urdf.joints`` and ``t:urdf.inertials``: the moving joints and link inertials
    of ``configs/ur10e.urdf`` as docs/model.md lists them; ``urdf.d1`` … ``urdf.d6``,
    ``urdf.a2``, ``urdf.a3``: its DH lengths (m)."""
    import math
    import xml.etree.ElementTree as ET

    root = ET.parse(ROOT / "configs" / "ur10e.urdf").getroot()
    rows, links = [], []
    xyz_of: dict[str, list[str]] = {}
    for j in root.iter("joint"):
        if j.get("type") != "revolute":
            continue
        o, lim = j.find("origin"), j.find("limit")
        assert o is not None and lim is not None
        xyz = (o.get("xyz") or "0 0 0").split()
        rpy = [_angle(float(v)) for v in (o.get("rpy") or "0 0 0").split()]
        lo, hi = float(lim.get("lower", 0)), float(lim.get("upper", 0))
        pos = f"±{_angle(hi)}" if lo == -hi else f"{_angle(lo)} … {_angle(hi)}"
        vel = float(lim.get("velocity", 0))
        v = _angle(vel) if "π" in _angle(vel) else f"{vel:.5g}"
        name = (j.get("name") or "").removesuffix("_joint")
        parent, child = j.find("parent"), j.find("child")
        assert parent is not None and child is not None
        xyz_of[name] = xyz
        links.append(child.get("link"))
        effort = _urdf_number(lim.get("effort", "0"))
        rows.append([name, f"{parent.get('link')} → {child.get('link')}",
                     " ".join(_urdf_number(x) for x in xyz), " ".join(rpy), pos,
                     f"{v} ({math.degrees(vel):.0f}°/s)", effort])  # fmt: skip
    head = ["joint", "parent → child", "origin xyz (m)", "origin rpy (rad)", "position",
            "velocity (rad/s)", "effort (N·m)"]  # fmt: skip
    out = {"t:urdf.joints": _table(head, rows)}
    rows = []
    by_name = {lk.get("name"): lk for lk in root.iter("link")}
    for name in links:
        inertial = by_name[name].find("inertial")
        if inertial is None:
            continue
        o, m, i = (inertial.find(t) for t in ("origin", "mass", "inertia"))
        assert o is not None and m is not None and i is not None
        rows.append([
            (name or "").removesuffix("_link"), _urdf_number(m.get("value", "0")),
            " ".join(_urdf_number(x) for x in (o.get("xyz") or "0 0 0").split()),
            " ".join(_angle(float(v)) for v in (o.get("rpy") or "0 0 0").split()),
            " ".join(_urdf_number(i.get(k, "0")) for k in _INERTIA),
        ])  # fmt: skip
    head = ["link", "mass (kg)", "centre of mass (m, link frame)", "inertial rpy",
            "ixx ixy ixz iyy iyz izz (kg·m²)"]  # fmt: skip
    out["t:urdf.inertials"] = _table(head, rows)
    dh = {"d1": ("shoulder_pan", 2), "a2": ("elbow", 0), "a3": ("wrist_1", 0),
          "d4": ("wrist_1", 2), "d5": ("wrist_2", 1), "d6": ("wrist_3", 1)}  # fmt: skip
    for key, (joint, axis) in dh.items():
        x = float(xyz_of[joint][axis])
        out[f"urdf.{key}"] = _urdf_number(str(abs(x) if key.startswith("d") else x))
    return out


@cache
def _measurements() -> tuple[dict[str, str], dict[str, str]]:
    """The one-off measurements' values and tables (``docs/measurements``)."""
    vals: dict[str, str] = {}
    tabs: dict[str, str] = {}
    for prefix, fn, name in (
        ("fa", _false_alarm, "false-alarm-check.json"),
        ("fa10", _false_alarm, "false-alarm-check-phases10.json"),
        ("iso", _campaign, "isolation-campaign.json"),
        ("iso11", _campaign, "isolation-campaign-seed11.json"),
        ("campaign", _campaign, "campaign.json"),
        ("bp", _campaign, "bandpass-scan.json"),
        ("arms", _arms, "arm-identification.json"),
        ("fr", _friction, "friction.json"),
        ("tune", _tuning, "tuning.json"),
        ("fc", _field_conditions, "field-conditions.json"),
        ("fac", _false_alarm_conditions, "false-alarm-conditions.json"),
    ):
        v, t = fn(prefix, MEASUREMENTS / name)
        vals.update(v)
        tabs.update(t)
    vals.update(_threshold_widths("bp.band", MEASUREMENTS / "bandpass-thresholds.json"))
    # the isolation campaign pooled with the one of another seed (the same settings)
    for key in [k for k in vals if k.startswith("iso.") and k.endswith(".iso_right")]:
        label = key[len("iso.") : -len(".iso_right")]
        other = f"iso11.{label}.iso_right"
        if other in vals:
            right = int(vals[key]) + int(vals[other])
            scored = int(vals[f"iso.{label}.iso_scored"]) + int(vals[f"iso11.{label}.iso_scored"])
            if scored:
                vals[f"iso.iso_pooled_with.iso11.{label}"] = f"{100 * right / scored:.1f}"
    return vals, tabs


#: ``python docs/tools/docnumbers.py --measure NAME``: the commands (run in the project with
#: ``{out}`` a scratch folder), the file they write that becomes
#: ``docs/measurements/NAME.json``, and more of their files to keep (source -> target)
_CLI = ["-m", "ursafe.cli.main"]
#: ``python -c`` code that imports this tool (the commands run in the project's root)
_TOOL = "import sys; sys.path.insert(0, 'docs/tools'); import docnumbers; "
_BANDPASS = ["bandpass:low=1,high=60", "bandpass:low=0.5,high=40", "bandpass:low=2,high=100",
             "bandpass:low=1,high=150", "bandpass:low=1,high=[135,75,75,135,135,60]"]  # fmt: skip
MEASURE: dict[str, tuple[list[list[str]], str, dict[str, str]]] = {
    "false-alarm-check": (
        [
            [*_CLI, "identify", "-o", "{out}/identify"],
            ["benchmarks/false_alarm_check.py", "{out}", "{out}/identify/model.json", "1", "180"],
        ],
        "false_alarm_check.json",
        {},
    ),
    "false-alarm-check-phases10": (
        [
            [*_CLI, "identify", "-o", "{out}/identify"],
            ["benchmarks/false_alarm_check.py", "{out}", "{out}/identify/model.json", "10"],
        ],
        "false_alarm_check.json",
        {},
    ),
    "isolation-campaign": (
        [
            [
                *_CLI,
                "evaluate",
                "-c",
                "docs/measurements/isolation-campaign.toml",
                "--collisions",
                "270",
                "--seed",
                "3",
                "-o",
                "{out}",
            ]
        ],
        "summary.json",
        {},
    ),  # fmt: skip
    "isolation-campaign-seed11": (
        [
            [
                *_CLI,
                "evaluate",
                "-c",
                "docs/measurements/isolation-campaign.toml",
                "--collisions",
                "90",
                "--seed",
                "11",
                "-o",
                "{out}",
            ]
        ],
        "summary.json",
        {},
    ),  # fmt: skip
    "campaign": (
        [[*_CLI, "evaluate", "-o", "{out}"]],
        "summary.json",
        {
            "detection_rate.png": "docs/detection-extensions/detection_rate.png",
            "delay.png": "docs/detection-extensions/delay.png",
            "thresholds/N12T30.json": "docs/measurements/campaign-thresholds-N12T30.json",
        },
    ),
    "arm-identification": (
        [["-c", _TOOL + "docnumbers.measure_arms('{out}')"]],
        "arm-identification.json",
        {},
    ),
    "friction": (
        [["-c", _TOOL + "docnumbers.measure_friction('{out}')"]],
        "friction.json",
        {},
    ),
    "tuning": (
        [["-c", _TOOL + "docnumbers.measure_tuning('{out}')"]],
        "tuning.json",
        {},
    ),
    "false-alarm-conditions": (
        [
            [*_CLI, "identify", "-o", "{out}/identify"],
            [
                "-c",
                "from ursafe.workflows.field_conditions import false_alarm_under_conditions; "
                "false_alarm_under_conditions('{out}/identify/model.json', '{out}')",
            ],
        ],
        "false-alarm-conditions.json",
        {},
    ),
    "field-conditions": (
        [
            [
                "-c",
                "from ursafe.workflows.field_conditions import measure_field_conditions; "
                "measure_field_conditions('{out}')",
            ]
        ],
        "field-conditions.json",
        {},
    ),
    "bandpass-scan": (
        [
            [
                *_CLI,
                "evaluate",
                "-c",
                "docs/measurements/bandpass-scan.toml",
                "--collisions",
                "60",
                "--seed",
                "2",
                "--observer",
                "momentum",
                *(x for b in _BANDPASS for x in ("--observer", b)),
                "-o",
                "{out}",
            ]
        ],
        "summary.json",
        {"thresholds/validation.json": "docs/measurements/bandpass-thresholds.json"},
    ),  # fmt: skip
}


#: the runs of :func:`measure_arms`: (label, arm, drive-gain payload [kg]): half the
#: rated payload (UR's data sheets), the rule of ``tests/workflows/test_identify_arms.py``, and the
#: UR10e also with its own default payload (the paper's 2.805 kg)
ARM_RUNS = [("ur3e", "ur3e", 1.5), ("ur5e", "ur5e", 2.5), ("ur10e", "ur10e", 5.0),
            ("ur10e-2.8kg", "ur10e", None), ("ur16e", "ur16e", 8.0), ("ur20", "ur20", 10.0),
            ("ur30", "ur30", 15.0)]  # fmt: skip


def measure_arms(out: str | Path, periods: int = 6) -> Path:
    """Identify every built-in arm in simulation (docs/robots.md's table) and write
    ``OUT/arm-identification.json``: per run the validation current RMS of each model
    and of the true one (the noise floor), the estimated and the true drive gains.

    The settings of ``tests/workflows/test_identify_arms.py``: ``periods`` periods of the
    identification trajectory, the default pipeline (the Coulomb transition identified
    from the data).
    """
    from ursafe.config import load_config
    from ursafe.io import write_json
    from ursafe.workflows.identify import run_identify

    out = Path(out)
    runs = []
    for label, arm, payload in ARM_RUNS:
        cfg = load_config(robot=arm)
        cfg["identify"]["periods"] = periods
        if payload is not None:
            cfg["identify"]["payload_mass"] = payload
        res = run_identify(cfg, out / label, lambda m: None)
        runs.append({
            "label": label, "robot": arm, "payload_mass": cfg["identify"]["payload_mass"],
            "rms_current": res.rms_current, "drive_gains": list(map(float, res.gains)),
            "true_drive_gains": list(map(float, res.truth["drive_gains"])),
        })  # fmt: skip
        print(f"[arms] {label} identified", file=sys.stderr, flush=True)
    target = out / "arm-identification.json"
    write_json(target, {"schema": "ursafe-arm-identification/1", "periods": periods, "runs": runs})
    return target


#: docs/friction.md's other real runs: (label, logs under the data folder; several: the
#: mean RMS)
FRICTION_RUNS = [
    ("identification 30 s / 12 harm.", ["identification/ur-20_02_10-30sec_12harm.csv"]),
    ("20 s / 12 harm.", ["identification/ur-20_02_05-20sec_12harm.csv"]),
    ("20 s / 5 harm.", ["identification/ur-20_02_06-20sec_5harm.csv"]),
    ("20 s / 7 harm.", ["identification/ur-20_02_10-20sec_7harm.csv"]),
    ("drive gains 50 s / 14 harm.", ["drive_gains/ur-20_02_19_14harm50sec.csv"]),
    ("drive gains 01_31 unloaded", ["drive_gains/ur-20_01_31-unload.csv"]),
    ("drive gains 19_12_23 free", ["drive_gains/ur-19_12_23_free.csv"]),
    ("collision_free", ["collision/collision_free.csv"]),
    ("static poses p1–p10 (mean)", [f"validation/ur-20_01_17-p{k}.csv" for k in range(1, 11)]),
]
#: the friction variants of docs/friction.md: label -> ``ursafe friction`` options
FRICTION_VARIANTS = {
    "hold": [],
    "smooth": ["--transition", "smooth"],
    "play-auto": ["--play", "auto"],
}


def measure_friction(out: str | Path, data: Path | None = None) -> Path:
    """docs/friction.md's measurements on the real logs: ``ursafe friction`` on the six
    single-joint runs of ``docs/results-real/identify/model.json`` per variant, compared
    on rows 700–4200 of the validation run, and the hold model against the linear one on
    the other real runs. Writes ``OUT/friction.json``."""
    import dataclasses
    import subprocess

    import numpy as np

    from ursafe.config import load_config
    from ursafe.estimation.model_file import load_model
    from ursafe.io import write_json
    from ursafe.model import load_robot_config
    from ursafe.processing.filtering import ProcessingConfig
    from ursafe.processing.load import load_signals_rows
    from ursafe.settings import Settings
    from ursafe.validation.friction import compare_friction

    data = data or data_dir()
    if data is None:
        raise FileNotFoundError("the real UR10e logs ($URSAFE_DATA)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    config = ROOT / "configs" / "ur10e-real.toml"
    linear = ROOT / "docs" / "results-real" / "identify" / "model.json"
    joints = [str(data / "jointwise" / f"ur-20_01_22-joint_{j}.csv") for j in range(1, 7)]
    val = data / "validation" / "ur-20_01_17-ptp_10_points.csv"
    variants = {}
    for name, options in FRICTION_VARIANTS.items():
        done = out / f"variant-{name}.json"
        if done.is_file():  # a rerun into the same folder keeps the fits
            variants[name] = _read(done)
            continue
        argv = [sys.executable, "-m", "ursafe.cli.main", "friction", str(linear), *joints,
                "-c", str(config), *options, "--validate", str(val), "--rows", "700:4200",
                "-o", str(out / f"model-{name}.json"), "--json"]  # fmt: skip
        p = subprocess.run(argv, cwd=ROOT, check=True, capture_output=True, text=True)
        variants[name] = json.loads(p.stdout)
        done.write_text(p.stdout)
        print(f"[friction] {name} fitted", file=sys.stderr, flush=True)
    cfg = load_config(config)
    robot = load_robot_config(Settings.from_config(cfg))
    pcfg = ProcessingConfig.from_dict(cfg.get("processing"))
    models = {"linear": load_model(linear), "hold": load_model(out / "model-hold.json")}
    runs = []
    for label, logs in FRICTION_RUNS:
        rms: dict[str, list[list[float]]] = {"linear": [], "hold": []}
        # the static poses never move: keep their samples
        cfg_log = dataclasses.replace(pcfg, trim_rest=False) if len(logs) > 1 else pcfg
        for log in logs:
            c = compare_friction(robot, models, load_signals_rows(data / log, cfg_log))
            for m in rms:
                rms[m].append(c["models"][m]["rms"])
        runs.append({"label": label, "logs": logs,
                     **{m: np.mean(v, axis=0).tolist() for m, v in rms.items()}})  # fmt: skip
        print(f"[friction] {label} compared", file=sys.stderr, flush=True)
    target = out / "friction.json"
    write_json(target, {"schema": "ursafe-friction-check/1", "variants": variants, "runs": runs})
    return target


def _friction(prefix: str, path: Path) -> tuple[dict[str, str], dict[str, str]]:
    """Values and tables of :func:`measure_friction`'s JSON."""
    if not path.is_file():
        return {}, {}
    from ursafe.workflows.paper import PAPER_RMS

    d = _read(path)
    hold = d["variants"]["hold"]["comparison"]
    lin = hold["models"]["linear"]
    out: dict[str, str] = {}

    def cells(x: list[float | None]) -> list[str]:
        return ["–" if v is None or v != v else f"{v:.2f}" for v in x]

    rows = [["paper (linear)", *cells(PAPER_RMS)], ["**linear** (model.json)", *cells(lin["rms"])]]
    names = {"smooth": "Stribeck, smooth", "hold": "**Stribeck, hold (default)**",
             "play-auto": "Stribeck, hold, play auto"}  # fmt: skip
    for v in ("smooth", "hold", "play-auto"):
        nl = d["variants"][v]["comparison"]["models"]["nonlinear"]
        rows.append([names[v], *cells(nl["rms"])])
        for j, x in enumerate(nl["rms"], 1):
            out[f"{prefix}.{v}.{j}"] = f"{x:.2f}"
    for j, x in enumerate(lin["rms"], 1):
        out[f"{prefix}.linear.{j}"] = f"{x:.2f}"
    tables = {f"{prefix}.validation": _table(["", "1", "2", "3", "4", "5", "6"], rows)}
    head = ["", "still 5", "still 6", *(f"slow {j}" for j in range(1, 7))]
    rows = [["**linear**", *cells(lin["rms_stand_still"][4:]), *cells(lin["rms_slow"])]]
    for v in ("smooth", "hold"):
        nl = d["variants"][v]["comparison"]["models"]["nonlinear"]
        rows.append([names[v], *cells(nl["rms_stand_still"][4:]), *cells(nl["rms_slow"])])
    tables[f"{prefix}.slow"] = _table(head, rows)
    for j in range(6):
        out[f"{prefix}.still.{j + 1}"] = f"{100 * hold['fraction_stand_still'][j]:.0f}"
        out[f"{prefix}.slow.{j + 1}"] = f"{100 * hold['fraction_slow'][j]:.1f}"
        out[f"{prefix}.moving.linear.{j + 1}"] = f"{lin['rms_moving'][j]:.2f}"
        nl = hold["models"]["nonlinear"]
        out[f"{prefix}.moving.hold.{j + 1}"] = f"{nl['rms_moving'][j]:.2f}"
    out[f"{prefix}.samples"] = str(hold["samples"])
    nl = {v: d["variants"][v]["comparison"]["models"]["nonlinear"] for v in FRICTION_VARIANTS}
    for j in (5, 6):
        out[f"{prefix}.still_rms.linear.{j}"] = f"{lin['rms_stand_still'][j - 1]:.2f}"
        out[f"{prefix}.still_rms.hold.{j}"] = f"{nl['hold']['rms_stand_still'][j - 1]:.2f}"

    def count(worse: str, than: list[float]) -> str:
        return str(sum(a > b for a, b in zip(nl[worse]["rms"], than, strict=True)))

    out[f"{prefix}.hold_better"] = str(6 - int(count("hold", lin["rms"])))
    out[f"{prefix}.smooth_worse"] = count("smooth", lin["rms"])
    out[f"{prefix}.play_worse"] = count("play-auto", nl["hold"]["rms"])
    out[f"{prefix}.rest_speed"] = _fmt(hold["rest_speed"])
    out[f"{prefix}.min_duration"] = _fmt(hold["min_duration"])
    rows, better = [], 0
    for r in d["runs"]:
        pairs = list(zip(r["linear"], r["hold"], strict=True))
        rows.append([r["label"], *(f"{a:.2f} → {b:.2f}" for a, b in pairs)])
        better += sum(b < a for a, b in pairs)
    out[f"{prefix}.runs.better"] = str(better)
    out[f"{prefix}.runs.cells"] = str(6 * len(d["runs"]))
    tables[f"{prefix}.runs"] = _table(["run", "1", "2", "3", "4", "5", "6"], rows)
    return out, tables


def measure_tuning(out: str | Path, data: Path | None = None) -> Path:
    """docs/observer-tuning.md's tables on the real logs, for the model of
    ``docs/results-real``: ``ursafe tune kalman`` on the six single-joint runs (raw and
    filtered current) and ``ursafe tune ndob`` for β = 30 and β = 30,30,30,10,10,10.
    Writes ``OUT/tuning.json``."""
    import subprocess

    data = data or data_dir()
    if data is None:
        raise FileNotFoundError("the real UR10e logs ($URSAFE_DATA)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model = str(ROOT / "docs" / "results-real" / "identify" / "model.json")
    config = ["-c", str(ROOT / "configs" / "ur10e-real.toml")]
    joints = [str(data / "jointwise" / f"ur-20_01_22-joint_{j}.csv") for j in range(1, 7)]
    runs = {
        "kalman": ["tune", "kalman", model, *joints, *config],
        "kalman_filtered": ["tune", "kalman", model, *joints, *config, "--filtered-current"],
        "ndob_30": ["tune", "ndob", model, "--beta", "30", *config],
        "ndob_wrist": ["tune", "ndob", model, "--beta", "30,30,30,10,10,10", *config],
    }
    res = {}
    for name, args in runs.items():
        argv = [sys.executable, "-m", "ursafe.cli.main", *args, "--json"]
        p = subprocess.run(argv, cwd=ROOT, check=True, capture_output=True, text=True)
        res[name] = json.loads(p.stdout)
        print(f"[tuning] {name}", file=sys.stderr, flush=True)
    kp = res["kalman"]["params"]
    ident = "Q_p=[{}],R_qd=[{}]".format(
        *(",".join(f"{x:.6g}" for x in kp[k]) for k in ("Q_p", "R_qd"))
    )
    specs = {
        "kalman": "kalman", **{f"kalman_{q}": f"kalman:{ident},Q_tau={q}" for q in (1000, 100, 10)},
        "ndob": "ndob", "ndob_lmi": "ndob:gain=lmi,beta=30",
        "ndob_lmi_wrist": "ndob:gain=lmi,beta=[30,30,30,10,10,10]",
    }  # fmt: skip
    th = out / "thresholds.json"
    argv = [sys.executable, "-m", "ursafe.cli.main", "thresholds", model,
            str(data / "collision" / "collision_free.csv"), *config, "-o", str(th),
            *(x for spec in specs.values() for x in ("--observer", spec))]  # fmt: skip
    subprocess.run(argv, cwd=ROOT, check=True, capture_output=True, text=True)
    argv = [sys.executable, "-m", "ursafe.cli.main", "detect", model,
            str(data / "collision" / "collision_wrist.csv"), "--thresholds", str(th), *config,
            "--json"]  # fmt: skip
    p = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)
    if p.returncode not in (0, 1):  # 1: a collision was found
        raise RuntimeError(p.stderr)
    report = json.loads(p.stdout)
    bounds = _read(th)["detectors"]
    res["detectors"] = {
        name: {"spec": spec, "lower": bounds[spec]["lower"], "upper": bounds[spec]["upper"],
               "n_events": report["detectors"][spec]["n_events"],
               "first_detection": report["detectors"][spec]["first_detection"]}
        for name, spec in specs.items()
    }  # fmt: skip
    print("[tuning] thresholds and detection", file=sys.stderr, flush=True)
    target = out / "tuning.json"
    from ursafe.io import write_json

    write_json(target, {"schema": "ursafe-tuning-check/1", "model": model, **res})
    return target


def _tuning(prefix: str, path: Path) -> tuple[dict[str, str], dict[str, str]]:
    """Values and tables of :func:`measure_tuning`'s JSON."""
    if not path.is_file():
        return {}, {}
    d = _read(path)
    k, kf = d["kalman"], d["kalman_filtered"]
    out: dict[str, str] = {f"{prefix}.dt": _fmt(round(k["dt"], 4))}
    rows = []
    for j in range(len(k["tau_um_std"])):
        rows.append([
            str(j + 1), str(k["tau_um_samples"][j]), _num(k["tau_um_mean"][j], 3),
            _num(k["tau_um_std"][j], 3), _sig(k["params"]["Q_p"][j], 3),
            str(k["R_qd_segments"][j]), _sig(k["R_qd_std"][j], 2),
            _fmt(float(_sig(k["params"]["R_qd"][j], 3))), _fmt(float(_sig(k["R_p_median"][j], 2))),
        ])  # fmt: skip
        out[f"{prefix}.std_filtered.{j + 1}"] = f"{kf['tau_um_std'][j]:.2f}"
    head = ["joint", "samples", "mean τ_um [N m]", "std τ_um [N m]", "`Q_p` [(N m)² s]",
            "segments", "std q̇ [rad/s]", "`R_qd` [(rad/s)²]", "median R_p,ii"]  # fmt: skip
    tables = {f"{prefix}.kalman": _table(head, rows)}
    from ursafe.config import load_config

    kal = load_config()["observers"]["kalman"]
    ratio = [float(kal["R_qd"]) / x for x in k["params"]["R_qd"]]
    out[f"{prefix}.R_qd_ratio_min"] = f"{min(ratio):.0f}"
    out[f"{prefix}.R_qd_ratio_max"] = f"{max(ratio):.0f}"
    a, w = d["ndob_30"], d["ndob_wrist"]
    out[f"{prefix}.xi"] = f"{a['xi']:.1f}"
    out[f"{prefix}.xi_half"] = f"{a['xi'] / 2:.1f}"
    out[f"{prefix}.sigma2"] = f"{a['sigma2']:.2f}"
    out[f"{prefix}.samples"] = str(a["n_samples"])
    out[f"{prefix}.safety"] = _fmt(a["safety"])
    out[f"{prefix}.rate_30"] = f"{a['rate_guaranteed']:.0f}"
    out[f"{prefix}.rate_wrist"] = f"{w['rate_guaranteed']:.1f}"

    def rng(lo: float, hi: float) -> str:
        return f"{lo:.0f}" if round(lo) == round(hi) else f"{lo:.0f}–{hi:.0f}"

    rows = []
    for j in range(len(a["Y"])):
        rows.append([
            str(j + 1), f"{a['y_analytic'][j]:.1f}",
            f"{a['Y'][j][j]:.1f}", rng(a["rate_joint_min"][j], a["rate_joint_max"][j]),
            f"{w['Y'][j][j]:.1f}", rng(w["rate_joint_min"][j], w["rate_joint_max"][j]),
        ])  # fmt: skip
    wrist = [x for j in (3, 4, 5) for x in (w["rate_joint_min"][j], w["rate_joint_max"][j])]
    out[f"{prefix}.wrist_rate_min"] = f"{min(wrist):.0f}"
    out[f"{prefix}.wrist_rate_max"] = f"{max(wrist):.0f}"
    head = ["joint", "Eq. 21, β = 30: y", "LMI β = 30: Y_ii", "(YM⁻¹)_ii",
            "LMI β = 30,30,30,10,10,10: Y_ii", "(YM⁻¹)_ii"]  # fmt: skip
    tables[f"{prefix}.ndob"] = _table(head, rows)
    dets = d.get("detectors")
    if dets:

        def band(x: dict[str, Any], j: int) -> str:
            return f"[{_num(x['lower'][j], 2)}, {_num(x['upper'][j], 2)}]"

        def wrist(x: dict[str, Any]) -> str:
            w = [max(abs(x["lower"][j]), abs(x["upper"][j])) for j in (3, 4, 5)]
            return f"±{min(w):.1f}–{max(w):.1f}"

        names = {"kalman": "defaults (Q_tau 1000)"}
        names.update({f"kalman_{q}": f"identified, Q_tau {q}" for q in (1000, 100, 10)})
        rows = [[lab, " ".join(band(dets[n], j) for j in range(3)), wrist(dets[n]),
                 str(dets[n]["n_events"]), f"{dets[n]['first_detection']:.3f} s"]
                for n, lab in names.items()]  # fmt: skip
        head = ["Kalman tuning", "bounds joints 1–3 [N m]", "bounds joints 4–6 [N m]",
                "events", "first detection"]  # fmt: skip
        tables[f"{prefix}.kalman_detect"] = _table(head, rows)
        names = {"ndob": "`ndob` (Eq. 21, β = 30)", "ndob_lmi": "`ndob:gain=lmi,beta=30`",
                 "ndob_lmi_wrist": "`ndob:gain=lmi,beta=[30,30,30,10,10,10]`"}  # fmt: skip
        rows = [[lab, " ".join(band(dets[n], j) for j in range(3)),
                 *(band(dets[n], j) for j in (3, 4, 5)), str(dets[n]["n_events"]),
                 f"{dets[n]['first_detection']:.3f} s"]
                for n, lab in names.items()]  # fmt: skip
        head = ["detector", "joints 1–3 [N m]", "joint 4", "joint 5", "joint 6", "events",
                "first detection"]  # fmt: skip
        tables[f"{prefix}.ndob_detect"] = _table(head, rows)
    return out, tables


def _arms(prefix: str, path: Path) -> tuple[dict[str, str], dict[str, str]]:
    """Values and the table of :func:`measure_arms`' JSON."""
    if not path.is_file():
        return {}, {}
    d = _read(path)
    out: dict[str, str] = {f"{prefix}.periods": str(d["periods"])}
    rows, worst_all = [], []
    for r in d["runs"]:
        rc = r["rms_current"]
        ratio = [a / b for a, b in zip(rc["pc"], rc["truth"], strict=True)]
        ols = [a / b for a, b in zip(rc["ols"], rc["truth"], strict=True)]
        err = 100 * (r["drive_gains"][0] / r["true_drive_gains"][0] - 1)
        worst_all += ratio
        lab = r["label"]
        out[f"{prefix}.{lab}.worst"] = f"{max(ratio):.2f}"
        for j, x in enumerate(ratio, 1):
            out[f"{prefix}.{lab}.{j}"] = f"{x:.2f}"
        name = f"{r['robot']} ({_fmt(r['payload_mass'])} kg)"
        rows.append([name, " ".join(f"{x:.2f}" for x in ratio), f"{max(ratio):.2f}",
                     f"{max(ols):.2f}", f"{_num(err, 1)} %"])  # fmt: skip
    out[f"{prefix}.n"] = str(len(d["runs"]))
    out[f"{prefix}.within110"] = str(sum(float(out[f"{prefix}.{r['label']}.worst"]) <= 1.10
                                         for r in d["runs"]))  # fmt: skip
    out[f"{prefix}.min"] = f"{min(worst_all):.2f}"
    out[f"{prefix}.max"] = f"{max(worst_all):.2f}"
    head = ["robot (drive-gain payload)", "pc / truth per joint", "worst", "OLS worst",
            "joint-1 gain error"]  # fmt: skip
    return out, {f"{prefix}.table": _table(head, rows)}


def _field_conditions(prefix: str, path: Path) -> tuple[dict[str, str], dict[str, str]]:
    """Values and the table of :func:`~ursafe.workflows.field_conditions.
    measure_field_conditions`' JSON: per condition over the arms, the false events
    (outside the collisions), the hard and soft delays [ms] and the drift found."""
    if not path.is_file():
        return {}, {}
    from ursafe.workflows.field_conditions import CONDITIONS

    runs = _read(path)["runs"]
    arms = sorted({r["arm"] for r in runs})
    out: dict[str, str] = {f"{prefix}.n_arms": str(len(arms))}
    rows = []
    hard_all: list[float] = []
    soft_all: list[float] = []
    for name, (_, mass, declared, expect) in CONDITIONS.items():
        rs = [r for r in runs if r["condition"] == name]
        if not rs:
            continue
        hard = [r["delays"][0] for r in rs if r["delays"][0] is not None]
        soft = [r["delays"][1] for r in rs if r["delays"][1] is not None]
        missed = sum(d is None for r in rs for d in r["delays"])
        false = sum(len(r["false_positives"]) for r in rs)
        kinds = [{f["kind"] for f in r["drift"]} for r in rs]
        first = [
            min(f["t"] for f in r["drift"] if f["kind"] == expect)
            for r in rs
            if expect and any(f["kind"] == expect for f in r["drift"])
        ]
        if expect:
            found = f"{expect}: {len(first)}/{len(rs)}, by {max(first):.1f} s" if first else "none"
        else:
            found = "none" if not any(kinds) else f"{sum(bool(k) for k in kinds)}/{len(rs)}"
        if declared:
            hard_all += hard
            soft_all += soft
        key = name.replace(" ", "_")
        if name == "calibration":
            out[f"{prefix}.calib.hard_ms_max"] = f"{1e3 * max(hard):.0f}"
            out[f"{prefix}.calib.soft_ms_min"] = f"{1e3 * min(soft):.0f}"
            out[f"{prefix}.calib.soft_ms_max"] = f"{1e3 * max(soft):.0f}"
        masses = [abs(r["payload_mass"] - mass) for r in rs if r["payload_mass"] is not None]
        if not declared and masses:
            out[f"{prefix}.{key}.mass_err_max"] = f"{max(masses):.2f}"
        rows.append([
            name, "yes" if declared else "no", str(false), str(missed),
            f"{1e3 * min(hard):.0f}–{1e3 * max(hard):.0f}" if hard else "–",
            f"{1e3 * min(soft):.0f}–{1e3 * max(soft):.0f}" if soft else "–", found,
        ])  # fmt: skip
    out[f"{prefix}.hard_ms_min"] = f"{1e3 * min(hard_all):.0f}"
    out[f"{prefix}.hard_ms_max"] = f"{1e3 * max(hard_all):.0f}"
    out[f"{prefix}.soft_ms_min"] = f"{1e3 * min(soft_all):.0f}"
    out[f"{prefix}.soft_ms_max"] = f"{1e3 * max(soft_all):.0f}"
    head = ["condition", "payload declared", "false events", "missed", "hard delay (ms)",
            "soft delay (ms)", "drift reported"]  # fmt: skip
    return out, {f"{prefix}.table": _table(head, rows)}


def _false_alarm_conditions(prefix: str, path: Path) -> tuple[dict[str, str], dict[str, str]]:
    """Values and the table of :func:`~ursafe.workflows.field_conditions.
    false_alarm_under_conditions`' JSON: per condition the events, hours, measured
    rate and its ratio to the stated one."""
    if not path.is_file():
        return {}, {}
    d = _read(path)
    stated = float(d["stated_per_hour"])
    out: dict[str, str] = {f"{prefix}.stated": _fmt(stated), f"{prefix}.rate": d["rate"]}
    rows = []
    for r in d["rows"]:
        ratio = r["measured_per_hour"] / stated
        key = r["condition"].replace(" ", "_")
        out[f"{prefix}.{key}.ratio"] = f"{ratio:.2f}"
        rows.append([r["condition"], str(r["events"]), f"{r['hours']:.2f}",
                     f"{r['measured_per_hour']:.1f}", f"{ratio:.2f}"])  # fmt: skip
    head = ["unseen runs", "events", "hours", "measured per hour", "measured / stated"]
    return out, {f"{prefix}.table": _table(head, rows)}


def measure(name: str) -> Path:
    """Run the program of ``MEASURE[name]`` (minutes to half an hour) and copy its JSON
    to ``docs/measurements/NAME.json``; ``make doc-numbers`` then updates the documents."""
    import shutil
    import subprocess
    import tempfile

    commands, result, keep = MEASURE[name]
    with tempfile.TemporaryDirectory(prefix=f"ursafe-{name}-") as tmp:
        for cmd in commands:
            argv = [sys.executable, *(a.format(out=tmp) for a in cmd)]
            subprocess.run(argv, cwd=ROOT, check=True)
        MEASUREMENTS.mkdir(exist_ok=True)
        target = MEASUREMENTS / f"{name}.json"
        shutil.copyfile(Path(tmp) / result, target)
        for src, dst in keep.items():
            shutil.copyfile(Path(tmp) / src, ROOT / dst)
    return target


def tables() -> dict[str, str]:
    """Every generated table by name (``<!--t:NAME-->``)."""
    return dict(_measurements()[1])


# -- Typed-in numbers: a measured-looking number outside the marks ----------------------

#: a number, with an optional ``/N`` and a ``%`` / ``×`` suffix
_NUMBER = re.compile(
    r"(?<![\w.−/\\-])[−-]?\d+(?:\.\d+)*(?:/\d+(?:\.\d+)?)?(?:\s?(?:%|×))?(?![\w/])"
)
#: what precedes a number that names something instead of measuring it
_REFERENCE = re.compile(
    r"(§|\bEqs?\.\s?\(?|\bTables?\s|\bFig(?:ure)?s?\.?\s|\bSection\s|\brelease\s|"
    r"\bversion\s|\bPolyScope\s|\bISO\s|\bPython\s≥\s|\bv)$"
)


def _blank(m: re.Match[str]) -> str:
    return "".join("\n" if c == "\n" else " " for c in m.group(0))


def prose(text: str) -> str:
    """``text`` with everything that is not prose blanked, line numbers kept: code
    (fenced and inline), math, marks and generated tables, comments, link targets."""
    for pattern in (
        r"```.*?```",
        r"\$\$.*?\$\$",
        TABLE.pattern,
        MARK.pattern,
        r"<!--.*?-->",
        r"`[^`\n]*`",
        r"\$[^$\n]*\$",
        r"\]\([^)\n]*\)",
        r"https?://\S+",
    ):
        text = re.sub(pattern, _blank, text, flags=re.S)
    return text


def measured_looking(token: str) -> bool:
    """A decimal, a percentage, a factor (``×``) or a fraction: what a measurement
    prints. Integers (joint 3, 200 collisions, 500 Hz) are not checked."""
    return bool(re.search(r"\d[.]\d|%|×|\d/\d", token)) and not re.fullmatch(
        r"\d+(?:\.\d+){2,}",
        token,  # a version, 2.4.5
    )


def _paper_quote(before: str, line: str) -> bool:
    """The number is in a sentence that names the paper before it (``before``: the prose
    up to the number), or in a table row labelled as the paper's."""
    sentence = re.split(r"[.!?](?:\s|$)|\n\s*\n|\|", before)[-1]
    row_label = line.split("|")[1] if line.lstrip().startswith("|") else ""
    column = ""
    rows = before.split("\n")
    if rows[-1].lstrip().startswith("|"):
        k = len(rows) - 1
        while k > 0 and rows[k - 1].lstrip().startswith("|"):
            k -= 1
        cells = rows[k].split("|")
        i = rows[-1].count("|")
        column = cells[i] if k < len(rows) - 1 and i < len(cells) else ""
    return any("paper" in x.lower() for x in (sentence, row_label, column))


#: ``(document, text around the number, reason)``: numbers that are not measurements
ALLOWED: list[tuple[str, str, str]] = [
    ("*", "95 % upper bound", "a confidence level"),
    ("*", "90 % interval", "a confidence level"),
    ("*", "90 % Poisson", "a confidence level"),
    ("*", "1.5 √S", "the super-twisting tuning rule T₁ = 1.5 √S₁ (Garofalo et al.), a constant"),
    ("*", "1.4826 MAD", "the MAD's consistency constant for a normal σ"),
    ("cli-conventions.md", "every ~10 % of its work", "the progress-line convention"),
    ("formats.md", "on a 0.01 s grid", "the limit check's grid, a definition of the field"),
    ("formats.md", "more than 10× its 99 %", "the outlier rule of the code, a definition"),
    ("log-format.md", "0.0 if none", "the field's convention"),
    ("observers.md", "both × 1.1", "the safety factor of ndob_bounds, a constant"),
    ("observers.md", "to the 0.01 N·m", "the printed precision"),
    ("observers.md", "0.5772 α", "the Euler–Mascheroni constant"),
    ("observers.md", "is a 10–30 % error", "the arithmetic of an example (a few N·m of ~10 N)"),
    ("observers.md", "is a ~10 % error", "the arithmetic of an example (10 cm on 1 m)"),
    ("observers.md", "(> 5 % of the", "the code's definition of a loaded joint"),
    ("simulation.md", "hard 0.03, soft 1.5", "the SPEC's documented defaults"),
    ("model.md", "The base (4.0 kg,", "the URDF's base mass, a literal of the file"),
    ("model.md", "(0, 0, −9.81) m/s²", "the gravity constant"),
    ("model.md", "Of the 6 ×", "a shape (6 × columns)"),
    (
        "observer-tuning.md",
        "variance (within 10 %)",
        "a tolerance of tests/observers/test_tuning.py",
    ),
    (
        "observer-tuning.md",
        "(within 15 %) recovered",
        "a tolerance of tests/observers/test_tuning.py",
    ),
    ("robots.md", "1.5707963267948966,", "a literal of the URDF files"),
    ("robots.md", "within 1.10 of", "the bound tests/workflows/test_identify_arms.py asserts"),
    ("observers.md", "within 15 % on every soft", "the campaign's force criterion (a column)"),
    (
        "identification.md",
        "at most 1.10× the true",
        "the bound tests/workflows/test_identify_robots.py asserts (MAX_RATIO)",
    ),
    (
        "identification.md",
        "within 3 % of the truth",
        "the tolerance tests/workflows/test_identify_robots.py asserts",
    ),
    (
        "identification.md",
        "to 1/8 of a grid step",
        "the refinement step of ursafe.estimation.transition (step / 8), a definition",
    ),
    (
        "robots.md",
        "30 % of the simulated ones",
        "the tolerance tests/workflows/test_identify_arms.py asserts",
    ),
    ("user-guide.md", "0.5 s check points", "the time step of the paper's trajectory file"),
    ("user-guide.md", "by **5–10 %**", "the paper's advice (§3.4)"),
]


def _allowed(doc: str, context: str) -> bool:
    return any(d in ("*", doc) and snippet in context for d, snippet, _ in ALLOWED)


def unmarked(text: str, doc: str = "") -> list[tuple[int, str, str]]:
    """``(line, number, line text)`` of every measured-looking number of ``text`` (the
    document ``doc``) that is neither a mark, in a generated table, a reference (§3.2,
    Eq. 21, Table 2), in a sentence that quotes the paper, nor in :data:`ALLOWED`."""
    out = []
    plain = prose(text)
    offset = 0
    for k, line in enumerate(plain.split("\n"), 1):
        for m in _NUMBER.finditer(line):
            token = m.group(0)
            if not measured_looking(token) or _REFERENCE.search(line[: m.start()]):
                continue
            rest = line[m.end() :]
            if ("/" in token and re.match(r"\s?(?:min|h|d)\b", rest)) or (
                token.endswith(" ×") and re.match(r"\s[A-Za-z0-9]", rest)
            ):
                continue  # a rate (1/10 min) or a shape (6 × N), not a measurement
            if _paper_quote(plain[: offset + m.start()], line):
                continue
            if _allowed(doc, " ".join(line[max(0, m.start() - 40) : m.end() + 40].split())):
                continue
            out.append((k, token, line.strip()))
        offset += len(line) + 1
    return out


def values(results: Path | None = None, results_real: Path | None = None) -> dict[str, str]:
    """Every documented value by key, formatted as the documentation prints it."""
    out = dict(_computed())
    out.update(config_values())
    out.update(_arm_values())
    out.update(_code_defaults())
    out.update(_data_values())
    out.update(_identify_values("sim", results or DOCS / "results"))
    out.update(_sim_detection_values(results or DOCS / "results"))
    out.update(_ndob_values("sim", results or DOCS / "results"))
    out.update(_sim_threshold_values(results or DOCS / "results"))
    real = results_real or DOCS / "results-real"
    out.update(_identify_values("real", real))
    out.update(_real_detection_values(real))
    out.update(_ndob_values("real", real))
    out.update(_pc_vs_ols(results or DOCS / "results", real))
    out.update(_crossval_values(DOCS / "crossval"))
    out.update(_code_constants())
    out.update(_trajectory_values())
    out.update(_urdf_tables())
    measured, tabs = _measurements()
    out.update(measured)
    out.update({f"t:{name}": table for name, table in tabs.items()})
    out["t:how-long"] = _readme_times()
    return out


def _readme_times() -> str:
    """The README's "How long" table (``t:how-long``) from docs/performance.md, as
    ``docs/tools/readme_times.py`` writes it."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "readme_times", Path(__file__).with_name("readme_times.py")
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return str(mod.table((DOCS / "performance.md").read_text())) + "\n"


def stale(
    text: str, vals: dict[str, str], where: str = "text"
) -> list[tuple[str, str, str | None]]:
    """``(key, written, current)`` of every mark whose value is not the current one
    (a generated table's key is ``t:NAME``)."""
    out = [
        (m.group(1), m.group(2), vals.get(m.group(1)))
        for m in MARK.finditer(text)
        if vals.get(m.group(1)) != m.group(2)
        and not (m.group(1).startswith("data.") and m.group(1) not in vals)
    ]
    for m in TABLE.finditer(text):
        if vals.get(f"t:{m.group(1)}") != m.group(2):
            out.append((f"t:{m.group(1)}", m.group(2), vals.get(f"t:{m.group(1)}")))
    return out


def update(text: str, vals: dict[str, str]) -> str:
    """``text`` with every known mark's value replaced by the current one."""
    sub: Callable[[re.Match[str]], str] = lambda m: (  # noqa: E731
        f"<!--n:{m.group(1)}-->{vals.get(m.group(1), m.group(2))}<!--/n-->"
    )
    table: Callable[[re.Match[str]], str] = lambda m: (  # noqa: E731
        f"<!--t:{m.group(1)}-->\n{vals.get('t:' + m.group(1), m.group(2))}<!--/t-->"
    )
    return TABLE.sub(table, MARK.sub(sub, text))


def main(argv: list[str] | None = None) -> int:
    """``python docs/tools/docnumbers.py [--check] [FILES]`` (default: docs/*.md, README.md);
    ``--measure NAME``: rerun one of the one-off measurements first (:data:`MEASURE`)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if "--measure" in args:
        k = args.index("--measure")
        name = args[k + 1] if k + 1 < len(args) else ""
        if name not in MEASURE:
            print(f"error: --measure needs one of {', '.join(MEASURE)}", file=sys.stderr)
            return 2
        print(f"wrote {measure(name)}", file=sys.stderr)
        del args[k : k + 2]
    check = "--check" in args
    files = [Path(a) for a in args if a != "--check"] or [
        *sorted(DOCS.glob("*.md")),
        ROOT / "README.md",
    ]
    vals = values()
    bad = 0
    for f in files:
        text = f.read_text()
        for key, written, current in stale(text, vals, str(f)):
            bad += 1
            now = "unknown key" if current is None else f"now {current}"
            print(f"{f}: {key} = {written} ({now})", file=sys.stderr)
        if not check:
            new = update(text, vals)
            if new != text:
                from ursafe.io import write_text

                write_text(f, new)
                print(f"updated {f}", file=sys.stderr)
    return 1 if (check and bad) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
