"""The ursafe trajectory file (JSON) and the importer of the paper's ``.mat`` files.

Format ``ursafe-trajectory`` version 1 (documented in ``docs/trajectory.md``)::

    {
      "format": "ursafe-trajectory", "version": 1,
      "harmonics": N, "period": T, "wf": 2π/T, "q0": [6],
      "a": [6 × [N]], "b": [6 × [N]],          # rad/s, Eq. (4)
      "c_pol": [6 × [6]],                     # quintic in seconds, lowest power first (derived)
      "limits": {"q_min": [6], "q_max": [6], "qd_max": [6], "qdd_max": [6]},
      "objective": "cond" | "logdet" | null,
      "cond": x | null, "cond_grid_dt": 0.1,  # cond(W_b) on the midpoint grid of that spacing
      "check": {... true maxima on a fine grid ...},
      "seed": S | null,
      "provenance": {"tool": "ursafe", "version": ..., "created": ISO-8601, "wall_time_s": ...,
                     "source": ..., ...}
    }

Only ``format``, ``version``, ``harmonics``, ``period``, ``q0``, ``a`` and ``b``
are required to run a trajectory; ``c_pol`` and ``wf`` are checked against the
coefficients when present (a file whose numbers disagree is rejected).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.io import read_json, write_json
from ursafe.trajectory.fourier import N_JOINTS, Trajectory
from ursafe.trajectory.limits import Limits

FORMAT = "ursafe-trajectory"
VERSION = 1
_REQUIRED = ("harmonics", "period", "q0", "a", "b")
#: Keys of ``meta`` written at the top level of the file, in this order.
META_KEYS = ("limits", "objective", "cond", "cond_grid_dt", "check", "seed", "provenance")


def trajectory_to_dict(traj: Trajectory) -> dict[str, Any]:
    """The JSON-ready dict of ``traj`` (coefficients, derived quintic and ``meta``)."""
    out: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "harmonics": traj.harmonics,
        "period": traj.period,
        "wf": traj.wf,
        "q0": traj.q0.tolist(),
        "a": traj.a.tolist(),
        "b": traj.b.tolist(),
        "c_pol": traj.c_pol.tolist(),
    }
    meta = dict(traj.meta)
    lim = meta.get("limits")
    if isinstance(lim, Limits):
        meta["limits"] = lim.to_dict()
    for key in META_KEYS:
        out[key] = meta.pop(key, None)
    out.update(meta)  # anything else the producer recorded
    return out


def save_trajectory(path: str | os.PathLike[str], traj: Trajectory) -> Path:
    """Write ``traj`` as an ursafe trajectory JSON file (atomically)."""
    p = Path(path)
    write_json(p, trajectory_to_dict(traj))
    return p


def trajectory_from_dict(data: Any, where: str = "trajectory") -> Trajectory:
    """Validate a loaded JSON object and build the :class:`Trajectory`."""
    if not isinstance(data, dict):
        raise InputError(f"{where}: not a trajectory file (top level is not an object)")
    if data.get("format") != FORMAT:
        raise InputError(f"{where}: not an {FORMAT} file (format = {data.get('format')!r})")
    if data.get("version") != VERSION:
        raise InputError(f"{where}: unsupported format version {data.get('version')!r}")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise InputError(f"{where}: incomplete trajectory file, missing {', '.join(missing)}")
    n = data["harmonics"]
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise InputError(f"{where}: harmonics must be a positive integer, got {n!r}")
    try:
        period = float(data["period"])
        a = np.array(data["a"], dtype=float)
        b = np.array(data["b"], dtype=float)
        q0 = np.array(data["q0"], dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: malformed coefficients ({exc})") from None
    for name, arr in (("a", a), ("b", b)):
        if arr.shape != (N_JOINTS, n):
            raise InputError(f"{where}: {name} must have shape (6, {n}), got {arr.shape}")
    meta = {
        k: v for k, v in data.items() if k not in (*_REQUIRED, "format", "version", "wf", "c_pol")
    }
    if meta.get("limits") is not None:
        if not isinstance(meta["limits"], dict):
            raise InputError(f"{where}: limits must be an object (q_min, q_max, qd_max, qdd_max)")
        meta["limits"] = Limits.from_mapping(meta["limits"], where=f"{where}: limits")
    for key in ("cond", "cond_grid_dt"):
        v = meta.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)):
            raise InputError(f"{where}: {key} must be a number, got {type(v).__name__}")
    for key in ("provenance", "check"):
        if meta.get(key) is not None and not isinstance(meta[key], dict):
            raise InputError(f"{where}: {key} must be an object, got {type(meta[key]).__name__}")
    try:
        traj = Trajectory(a, b, q0, period, meta)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    if "wf" in data and data["wf"] is not None:
        try:
            wf = float(data["wf"])
        except (TypeError, ValueError):
            raise InputError(f"{where}: wf must be a number, got {data['wf']!r}") from None
        if not math.isclose(wf, traj.wf, rel_tol=1e-9):
            raise InputError(f"{where}: wf = {wf!r} disagrees with 2π/period = {float(traj.wf)!r}")
    if data.get("c_pol") is not None:
        try:
            c = np.array(data["c_pol"], dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{where}: c_pol must be 6 x 6 numbers") from None
        if c.shape != (N_JOINTS, 6):
            raise InputError(f"{where}: c_pol must have shape (6, 6), got {c.shape}")
        _check_quintic(traj, c, where)
    return traj


def _check_quintic(traj: Trajectory, c: np.ndarray, where: str, tol: float = 1e-9) -> None:
    """Reject a stored quintic that does not reproduce the one solved from a, b, q0."""
    t = np.linspace(0.0, traj.period, 61)
    stored = np.vander(t, 6, increasing=True) @ c.T
    ours = np.vander(t, 6, increasing=True) @ traj.c_pol.T
    err = float(np.max(np.abs(stored - ours)))
    if not err <= tol * max(1.0, float(np.max(np.abs(ours)))):
        raise InputError(
            f"{where}: c_pol does not match the quintic solved from a, b, q0 "
            f"(max difference {err:.3g} rad): the file is corrupted or inconsistent"
        )


def load_trajectory(path: str | os.PathLike[str]) -> Trajectory:
    """Load an ursafe trajectory JSON file (raises :class:`InputError` naming the file)."""
    p = Path(path)
    if p.suffix.lower() == ".mat":
        return import_mat(p)
    data = read_json(p, what="trajectory file")
    return trajectory_from_dict(data, where=str(p))


# ------------------------------------------------------------------ .mat import
def _field(obj: Any, name: str) -> Any:
    return getattr(obj, name, None) if obj is not None else None


def import_mat(
    path: str | os.PathLike[str], default_limits: Limits | None = None, tol: float = 1e-8
) -> Trajectory:
    """Import one of the paper's authors' trajectory ``.mat`` files.

    Reads ``a``, ``b`` (6 × N), ``c_pol`` (6 × 6) and ``traj_par`` (T, wf, N, q0 and,
    when present, the limits). The power order of ``c_pol`` is not trusted: both
    orders are evaluated and the one for which ``q(0) = q0`` holds is taken (or, for
    files without ``q0``, the one meeting every boundary condition). The coefficients
    are then re-solved from ``a``, ``b``, ``q0`` and must reproduce the stored quintic.
    """
    import scipy.io

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: .mat file not found")
    try:
        mat = scipy.io.loadmat(p, squeeze_me=True, struct_as_record=False)
    except Exception as exc:  # scipy raises assorted errors on corrupt files
        raise InputError(f"{p}: cannot read as a MATLAB .mat file ({exc})") from None
    missing = [k for k in ("a", "b", "c_pol", "traj_par") if k not in mat]
    if missing:
        raise InputError(f"{p}: not a trajectory .mat file, missing {', '.join(missing)}")
    tp = mat["traj_par"]
    period = _field(tp, "T")
    if period is None:
        raise InputError(f"{p}: traj_par has no field T (the period)")
    try:
        period = float(period)
        a = np.atleast_2d(np.array(mat["a"], dtype=float))
        b = np.atleast_2d(np.array(mat["b"], dtype=float))
        c = np.array(mat["c_pol"], dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{p}: malformed fields ({exc})") from None
    if a.shape[0] != N_JOINTS and a.shape[-1] == N_JOINTS and a.ndim == 2:
        a, b = a.T, b.T  # N = 1 squeezes to (6,) -> atleast_2d gives (1, 6)
    if a.ndim != 2 or a.shape[0] != N_JOINTS or b.shape != a.shape:
        raise InputError(f"{p}: a and b must be 6 × N, got {a.shape} and {b.shape}")
    if c.shape != (N_JOINTS, 6):
        raise InputError(f"{p}: c_pol must be 6 × 6, got {c.shape}")
    n = a.shape[1]
    n_field = _field(tp, "N")
    if n_field is not None and int(n_field) != n:
        raise InputError(f"{p}: traj_par.N = {n_field} but a has {n} harmonics")
    wf = _field(tp, "wf")
    if wf is not None and not math.isclose(float(wf), 2 * math.pi / period, rel_tol=1e-9):
        raise InputError(f"{p}: traj_par.wf = {wf} disagrees with 2π/T = {2 * math.pi / period}")
    q0_field = _field(tp, "q0")

    # Fourier part at t = 0 (the quintic supplies the rest of q(0)).
    fourier0 = -(b / (2 * math.pi / period * np.arange(1, n + 1))).sum(axis=1)
    orders = {"lowest power first": c, "highest power first": c[:, ::-1]}
    chosen = None
    report: dict[str, float] = {}
    if q0_field is not None:
        q0 = np.array(q0_field, dtype=float).reshape(-1)
        if q0.shape != (N_JOINTS,):
            raise InputError(f"{p}: traj_par.q0 must have 6 entries, got {q0.size}")
        for name, cc in orders.items():
            err = float(np.max(np.abs(fourier0 + cc[:, 0] - q0)))
            report[name] = err
            if err <= tol and chosen is None:
                chosen = name
        if chosen is None:
            raise InputError(
                f"{p}: c_pol satisfies q(0) = q0 in neither power order "
                f"(errors {', '.join(f'{k}: {v:.3g}' for k, v in report.items())})"
            )
    else:
        for name, cc in orders.items():
            trial = Trajectory(a, b, fourier0 + cc[:, 0], period)
            err = float(np.max(np.abs(trial.c_pol - cc)))
            report[name] = err
            if err <= tol * max(1.0, float(np.max(np.abs(cc)))) and chosen is None:
                chosen = name
        if chosen is None:
            raise InputError(
                f"{p}: traj_par has no q0 and c_pol meets the boundary conditions in "
                "neither power order"
            )
        q0 = fourier0 + orders[chosen][:, 0]
    traj = Trajectory(a, b, q0, period)
    _check_quintic(traj, orders[chosen], str(p), tol=tol)
    lim_fields = {k: _field(tp, k) for k in ("q_min", "q_max", "qd_max", "q2d_max")}
    if all(v is not None for v in lim_fields.values()):
        limits: Limits | None = Limits.from_mapping(lim_fields, where=f"{p}: traj_par")
        lim_source = "traj_par"
    else:
        limits = default_limits
        lim_source = "not in file (config defaults)" if limits is not None else "not in file"
    t_smp = _field(tp, "t_smp")
    provenance = {
        "source": str(p.name),
        "imported_from": "MATLAB .mat (paper's authors)",
        "c_pol_order": chosen,
        "c_pol_q0_error": report,
        "limits_source": lim_source,
        "paper_check_dt": float(t_smp) if t_smp is not None else None,
    }
    return traj.with_meta(limits=limits, provenance=provenance, objective="cond", seed=None)
