"""Numbers quoted in the documentation, taken from the generated reports.

A number in ``docs/*.md`` that a program computes is not typed in: it is written as

    <!--n:KEY-->VALUE<!--/n-->

where ``KEY`` names a value of :func:`values`, read from the reports the reproduction
writes (``docs/results/`` by ``make results``, ``docs/results-real/`` by ``make
results-real``) or computed on the spot when that is fast (condition numbers of the
committed trajectories, base parameters). In rendered Markdown the comments are
invisible. ``python -m ursafe.docnumbers`` rewrites every ``VALUE`` from the current
reports (``--check``: only report the stale ones, exit 1 if any); a test runs the check,
so a regenerated report that changes a number makes the documentation's test fail until
the documentation follows.

Keys (``J`` = joint 1..6):

* ``sim.*`` from ``docs/results/identify`` (the simulated UR10e, the default config),
  ``real.*`` from ``docs/results-real/identify`` (the paper's logs, configs/ur10e-real.toml):
  ``gain.J``, ``gain_ols.J``, ``gain_tls.J`` (N·m/A), ``rms.METHOD.J`` (N·m),
  ``rmsA.METHOD.J`` (A), ``rre.METHOD.J`` (%, ``rre1``: one decimal),
  ``ratio.J`` (payload signal ratio),
  ``gain_std.J`` / ``gain_std_iid.J`` (robust / iid std of the gain), ``cond``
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
  (``docs/results-real/identify/model-nl-friction.json``): ``fv``, ``fc``, ``fs``,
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
  ``ursafe.observers.kalman_segments.KalmanTuningSettings``;
* ``cfg.SECTION.KEY``: a default of ``configs/ur10e.toml`` (``cfg.observers.ndob.beta``);
  a list is written comma-separated, ``cfg.SECTION.KEY.J`` is its J-th element (1-based).
  A changed default fails the documentation test until the documentation follows.
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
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
    from ursafe.observers.kalman_segments import KalmanTuningSettings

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
    for m, rms in v["rms"].items():
        for j, x in enumerate(rms, 1):
            out[f"{prefix}.rms2.{m}.{j}"] = f"{x:.2f}"
    nl = d / "model-nl-friction.json"
    if nl.is_file():
        fm = (_read(nl).get("extra") or {}).get("friction_model") or {}
        for row in fm.get("joints", []):
            j = row["joint"]
            for name in ("fv", "fc", "fs", "vs", "f0"):
                out[f"{prefix}.fric.{j}.{name}"] = _num(row[name], 3)
            out[f"{prefix}.fric.{j}.delta"] = _num(1000 * row["delta"], 3)
            out[f"{prefix}.fric.{j}.eps"] = _num(row["eps"], 4)
            for name in ("rms", "rms_linear"):
                out[f"{prefix}.fric.{j}.{name}"] = _num(row["diagnostics"][name], 3)
            out[f"{prefix}.fric.{j}.max_qd"] = f"{row['diagnostics']['max_abs_qd']:.1f}"
        rows = [r for r in fm.get("joints", []) if r.get("fitted")]
        if rows:
            delta = [1000 * r["delta"] for r in rows]
            infl = [r["diagnostics"]["std_inflation"] for r in rows]
            out[f"{prefix}.fric.delta_min"] = f"{min(delta):.1f}"
            out[f"{prefix}.fric.delta_max"] = f"{max(delta):.1f}"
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
    from ursafe.trajectory import load_trajectory
    from ursafe.trajectory.optimize import COND_DT, base_model_from_config, condition_number

    cfg = load_config()
    out = {f"truth.gain.{j}": f"{k:.2f}" for j, k in enumerate(cfg["simulation"]["drive_gains"], 1)}
    regressor, _ = base_model_from_config(cfg)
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
    from ursafe.trajectory.fileformat import import_mat
    from ursafe.trajectory.limits import Limits
    from ursafe.trajectory.optimize import COND_DT, base_model_from_config, condition_number

    cfg = load_config()
    sec = cfg["trajectory"]
    traj = import_mat(mat, default_limits=Limits.from_mapping(sec, where="[trajectory]"))
    regressor, _ = base_model_from_config(cfg)
    cond = condition_number(regressor, traj, float(sec.get("grid_dt", COND_DT)))
    return {"data.cond.paper": f"{cond:.1f}", "data.cond.paper2": f"{cond:.2f}"}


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
    return out


def stale(
    text: str, vals: dict[str, str], where: str = "text"
) -> list[tuple[str, str, str | None]]:
    """``(key, written, current)`` of every mark whose value is not the current one."""
    return [
        (m.group(1), m.group(2), vals.get(m.group(1)))
        for m in MARK.finditer(text)
        if vals.get(m.group(1)) != m.group(2)
        and not (m.group(1).startswith("data.") and m.group(1) not in vals)
    ]


def update(text: str, vals: dict[str, str]) -> str:
    """``text`` with every known mark's value replaced by the current one."""
    sub: Callable[[re.Match[str]], str] = lambda m: (  # noqa: E731
        f"<!--n:{m.group(1)}-->{vals.get(m.group(1), m.group(2))}<!--/n-->"
    )
    return MARK.sub(sub, text)


def main(argv: list[str] | None = None) -> int:
    """``python -m ursafe.docnumbers [--check] [FILES]`` (default: docs/*.md, README.md)."""
    args = list(sys.argv[1:] if argv is None else argv)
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
