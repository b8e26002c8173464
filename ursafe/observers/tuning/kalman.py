"""Kalman observer covariances from single-joint logs (paper §3.3.2).

:func:`tune_kalman` is behind ``ursafe tune kalman`` (:mod:`ursafe.cli.tuning`); the
full derivation is in docs/observer-tuning.md. Finding the moving joint and the
constant-velocity segments of a log is :mod:`ursafe.observers.tuning.segments`, the
``[observers.kalman]`` TOML block of a result :mod:`ursafe.observers.tuning.toml`.

KalmanObserver` as the paper describes:

* **unmodelled torque** :math:`\\tau_{um}` (Eq. 12): with no collision, Eq. (11)-(13)
  give :math:`\\tau_{um} = \\tau - (\\hat M\\ddot q + \\hat C\\dot q + \\hat F + \\hat g)`
  with :math:`\\tau = \\mathrm{diag}(K)\\,i` (measured current times drive gain). Each
  log moves one joint (found automatically: the largest path :math:`\\int|\\dot q|dt`,
  which must dominate every other joint's); joint ``i``'s variance is taken over the
  samples where joint ``i`` moves (:math:`|\\dot q_i| >` ``rest_velocity``) and every
  other joint is still. Positions are raw, velocities and accelerations are processed
  as for the identification (:func:`ursafe.processing.filtering.process`); the current
  is the raw one by default (that is what the observer's input carries, so its noise
  is part of the process noise), the filtered one on request. Gross outliers (the
  abrupt stop at the end of a run) beyond ``outlier`` robust standard deviations
  (1.4826 MAD) are dropped and counted.
* **velocity noise** :math:`R_{\\dot q}`: the variance of
  :math:`\\Delta\\dot q_i = \\dot q_i - \\bar{\\dot q}_i` over **constant-velocity
  segments**, found automatically in every log and for every joint
  (:func:`~ursafe.observers.tuning.segments.constant_velocity_segments`, whose module
  states the criteria: moving, nearly unaccelerated and flat for ``min_duration`` s).
  Per joint the segment variances are pooled (weights :math:`n_s - 1`); a
  joint with no segment gets the pooled value of all segments (reported as
  ``"pooled"``).
* :math:`R_p = \\hat M R_{\\dot q}\\hat M^T` is **not** stored: the observer forms it at
  every sample from ``R_qd`` (Eq. 28, §3.3.2); the result reports its median diagonal
  over the tuning samples.
* The observer's ``Q_p`` is a continuous-time intensity [(N m)² s] (its discrete
  momentum noise is ``Q_p dt``). White :math:`\\tau_{um}` of variance :math:`\\sigma^2`
  held over a sample changes the momentum by :math:`\\tau_{um}\\Delta t`, variance
  :math:`\\sigma^2\\Delta t^2`, hence ``Q_p = var(tau_um) * dt`` with the median
  sample time ``dt`` of the logs.
* The external-torque random walk ``Q_tau`` is the one parameter left to the user.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import ExcitationError, InputError
from ursafe.observers.base import vector_param
from ursafe.observers.dynamics import DynamicsModel
from ursafe.observers.kalman import KalmanObserver
from ursafe.observers.tuning.segments import (
    KalmanTuningSettings,
    Segment,
    constant_velocity_segments,
    moving_joint,
)

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.processing.filtering import ProcessingConfig
    from ursafe.settings.detection import ObserversSection

__all__ = ["KalmanTuning", "LogDiagnostics", "config_fallback", "tune_kalman"]


@dataclass
class LogDiagnostics:
    """Per-log diagnostics of :func:`tune_kalman` (joint 0-based)."""

    name: str
    joint: int
    dominance: float
    samples: int
    used: int
    outliers: int
    tau_um_mean: float
    tau_um_std: float
    tau_um_std_filtered: float
    segments: int

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["joint"] = self.joint + 1
        d["dominance"] = None if math.isinf(self.dominance) else self.dominance
        return d


@dataclass
class KalmanTuning:
    """Result of :func:`tune_kalman` (per-joint arrays of length ``n``).

    Attributes
    ----------
    Q_p : momentum process-noise intensity for the observer [(N m)² s] = ``tau_um_var * dt``.
    R_qd : velocity-measurement variance for the observer [(rad/s)²].
    tau_um_var, tau_um_mean : variance [(N m)²] and mean [N m] of :math:`\\tau_{um}`.
    tau_um_samples, tau_um_outliers : samples used / dropped per joint.
    tau_um_source : per joint ``"logs"`` or ``"config"`` (no log moved it; kept value).
    R_qd_segments, R_qd_samples : constant-velocity segments / samples per joint.
    R_qd_source : per joint ``"segments"``, ``"pooled"`` or ``"config"``.
    R_p_median : median diagonal of :math:`R_p = \\hat M R_{\\dot q}\\hat M^T` over the
        tuning samples [(N m s)²].
    dt : median sample time of the logs [s] (``Q_p = var * dt``).
    segments : every segment found. logs : per-log diagnostics. notes : remarks.
    settings : the settings used.
    """

    Q_p: np.ndarray
    R_qd: np.ndarray
    tau_um_var: np.ndarray
    tau_um_mean: np.ndarray
    tau_um_samples: np.ndarray
    tau_um_outliers: np.ndarray
    tau_um_source: list[str]
    R_qd_segments: np.ndarray
    R_qd_samples: np.ndarray
    R_qd_source: list[str]
    R_p_median: np.ndarray
    dt: float
    segments: list[Segment]
    logs: list[LogDiagnostics]
    settings: KalmanTuningSettings
    notes: list[str] = field(default_factory=list)

    @property
    def params(self) -> dict[str, list[float]]:
        """The identified ``[observers.kalman]`` parameters."""
        return {"Q_p": self.Q_p.tolist(), "R_qd": self.R_qd.tolist()}

    def to_dict(self) -> dict[str, Any]:
        return {
            "params": self.params,
            "tau_um_var": self.tau_um_var.tolist(),
            "tau_um_std": np.sqrt(self.tau_um_var).tolist(),
            "tau_um_mean": self.tau_um_mean.tolist(),
            "tau_um_samples": self.tau_um_samples.tolist(),
            "tau_um_outliers": self.tau_um_outliers.tolist(),
            "tau_um_source": self.tau_um_source,
            "R_qd_std": np.sqrt(self.R_qd).tolist(),
            "R_qd_segments": self.R_qd_segments.tolist(),
            "R_qd_samples": self.R_qd_samples.tolist(),
            "R_qd_source": self.R_qd_source,
            "R_p_median": self.R_p_median.tolist(),
            "dt": self.dt,
            "segments": [s.to_dict() for s in self.segments],
            "logs": [d.to_dict() for d in self.logs],
            "settings": dict(self.settings.__dict__),
            "notes": self.notes,
            "not_identified": "Q_tau (external-torque random walk): the one parameter left "
            "to the user",
        }


def _log_name(log: Log, i: int) -> str:
    src = getattr(log, "source", "") or ""
    return Path(src).name if src else f"log {i + 1}"


def tune_kalman(
    model: DynamicsModel,
    drive_gains: Any,
    logs: Sequence[Log],
    *,
    names: Sequence[str] | None = None,
    joints: Sequence[int | None] | None = None,
    processing: Any = None,
    settings: KalmanTuningSettings | None = None,
    fallback: dict[str, Any] | None = None,
) -> KalmanTuning:
    """Identify the Kalman observer's ``Q_p`` and ``R_qd`` from single-joint logs (§3.3.2).

    The steps: the unmodelled torque of each log's moving joint
    (:func:`_log_residuals`), ``Q_p`` from their pooled variance per joint
    (:func:`_process_noise`) and ``R_qd`` from the constant-velocity segments
    (:func:`_velocity_noise`).

    Parameters
    ----------
    model : DynamicsModel
        The identified model (with the friction smoothing the observer will use).
    drive_gains : array_like (n,)
        :math:`K` of :math:`\\tau = \\mathrm{diag}(K)\\,i` [N m / A].
    logs : sequence of :class:`~ursafe.experiment.log.Log`
        Raw single-joint logs (``t``, ``q``, ``qd``, ``current``), one joint moving in each;
        several logs may move the same joint (their samples are pooled).
    names : labels of the logs for messages (default: ``log.source`` or ``log k``).
    joints : the moving joint of each log (0-based; ``None`` = find it).
    processing : :class:`~ursafe.processing.filtering.ProcessingConfig` (default: the
        paper's settings) for the velocities, accelerations and filtered currents.
    settings : :class:`KalmanTuningSettings`.
    fallback : ``{"Q_p": ..., "R_qd": ...}`` kept for joints no log identifies; without
        it such a joint is an error.

    Returns
    -------
    KalmanTuning

    Raises
    ------
    InputError
        Bad logs, a log moving several joints, or joints no log covers (no fallback).
    ExcitationError
        No constant-velocity segment in any log (and no fallback), or too few samples.
    """
    from ursafe.processing.filtering import ProcessingConfig

    s = (settings or KalmanTuningSettings()).check()
    n = int(model.n)
    K = vector_param(drive_gains, n, "drive gains", positive=True)
    names = _check_logs(logs, names, joints)
    cfg = processing or ProcessingConfig()
    per_log = [
        _log_residuals(
            model, K, log, name, i, None if joints is None else joints[i], cfg, s
        )
        for i, (log, name) in enumerate(zip(logs, names, strict=True))
    ]  # fmt: skip
    fb = fallback or {}
    fb_Q = (
        None if fb.get("Q_p") is None else vector_param(fb["Q_p"], n, "fallback Q_p", nonneg=True)
    )
    fb_R = (
        None
        if fb.get("R_qd") is None
        else vector_param(fb["R_qd"], n, "fallback R_qd", positive=True)
    )
    dt = float(np.median(np.concatenate([lr.dt for lr in per_log])))
    notes: list[str] = []
    pn = _process_noise(per_log, n, dt, fb_Q, notes)
    segments = [sg for lr in per_log for sg in lr.segments]
    vn = _velocity_noise(segments, n, s, fb_R, notes)
    Mu = np.concatenate([lr.M for lr in per_log])
    R_p_diag = np.einsum("kij,j,kij->ki", Mu, vn.R_qd, Mu)
    return KalmanTuning(
        Q_p=pn.Q_p,
        R_qd=vn.R_qd,
        tau_um_var=pn.var,
        tau_um_mean=pn.mean,
        tau_um_samples=pn.samples,
        tau_um_outliers=pn.outliers,
        tau_um_source=pn.source,
        R_qd_segments=vn.segments,
        R_qd_samples=vn.samples,
        R_qd_source=vn.source,
        R_p_median=np.median(R_p_diag, axis=0),
        dt=dt,
        segments=segments,
        logs=[lr.diagnostics for lr in per_log],
        settings=s,
        notes=notes,
    )


def _check_logs(
    logs: Sequence[Log], names: Sequence[str] | None, joints: Sequence[int | None] | None
) -> list[str]:
    """The logs' labels (given or :func:`_log_name`), once the counts agree."""
    if not logs:
        raise InputError("tune kalman: give at least one single-joint log")
    names = (
        [str(x) for x in names]
        if names is not None
        else [_log_name(g, i) for i, g in enumerate(logs)]
    )
    if len(names) != len(logs):
        raise InputError(f"tune kalman: {len(names)} names for {len(logs)} logs")
    if joints is not None and len(joints) != len(logs):
        raise InputError(f"tune kalman: {len(joints)} joints for {len(logs)} logs")
    return names


@dataclass
class _LogResidual:
    """What one single-joint log gives :func:`tune_kalman`.

    Attributes
    ----------
    name : the log's label. joint : its moving joint (0-based).
    residual : :math:`\\tau_{um}` of the moving joint over the samples where it moves
        alone, outliers dropped.
    outliers : samples dropped as outliers.
    M : (m, n, n) the mass matrix at those samples.
    dt : the log's (processed) sample steps [s].
    segments : its constant-velocity segments (every joint).
    diagnostics : the log's :class:`LogDiagnostics`.
    """

    name: str
    joint: int
    residual: np.ndarray
    outliers: int
    M: np.ndarray
    dt: np.ndarray
    segments: list[Segment]
    diagnostics: LogDiagnostics


def _log_residuals(
    model: DynamicsModel,
    K: np.ndarray,
    log: Log,
    name: str,
    i: int,
    joint: int | None,
    cfg: ProcessingConfig,
    s: KalmanTuningSettings,
) -> _LogResidual:
    """The unmodelled torque of log ``i``'s moving joint (``joint``, or found by
    :func:`~ursafe.observers.tuning.segments.moving_joint`), its outliers and
    constant-velocity segments.

    Raises
    ------
    InputError
        Bad shapes, or a joint out of range.
    ExcitationError
        Fewer than 10 samples where the joint moves alone.
    """
    from ursafe.processing.filtering import process, signals

    n = int(model.n)
    where = name
    t_raw = np.asarray(log.t, dtype=float)
    qd_raw = np.asarray(log.qd, dtype=float)
    cur_raw = np.asarray(log.current, dtype=float)
    if qd_raw.ndim != 2 or qd_raw.shape[1] != n or cur_raw.shape != qd_raw.shape:
        raise InputError(
            f"{where}: qd/current have shapes {qd_raw.shape}/{cur_raw.shape}, expected (N, {n})"
        )
    p = process(log, cfg, where=where)
    sig = signals(p, where=where)
    t = np.asarray(sig.t, dtype=float)
    q = np.asarray(sig.q, dtype=float)
    qd = np.asarray(sig.qd, dtype=float)
    qdd = np.asarray(sig.qdd, dtype=float)
    if joint is not None:
        k = int(joint)
        if not 0 <= k < n:
            raise InputError(f"{where}: joint {k + 1} out of range 1..{n}")
        ratio = math.nan
    else:
        k, ratio = moving_joint(t, qd, s.dominance, where)
    M = np.asarray(model.mass_matrix(q), dtype=float).reshape(-1, n, n)
    # the friction the observers will use (a nonlinear model's hold state: along t)
    series = getattr(model, "friction_series", None)
    kw = {"q": q} if getattr(model, "friction_needs_q", False) else {}
    fric = series(t, qd, **kw) if series is not None else model.friction(qd, **kw)
    tau_model = (
        np.einsum("kij,kj->ki", M, qdd)
        + np.asarray(model.coriolis(q, qd), dtype=float).reshape(-1, n)
        + np.asarray(fric, dtype=float).reshape(-1, n)
        + np.asarray(model.gravity(q), dtype=float).reshape(-1, n)
    )
    cur = np.asarray(p.current, dtype=float) if s.current == "raw" else np.asarray(sig.current)
    r_all = cur[:, k] * K[k] - tau_model[:, k]
    r_filt = np.asarray(sig.current, dtype=float)[:, k] * K[k] - tau_model[:, k]
    others = np.delete(np.arange(n), k)
    mask = np.abs(qd[:, k]) > s.rest_velocity
    if others.size:
        mask &= np.all(np.abs(qd[:, others]) <= s.rest_velocity, axis=1)
    r = r_all[mask]
    n_out = 0
    if s.outlier > 0 and r.size:
        med = np.median(r)
        mad = 1.4826 * np.median(np.abs(r - med))
        if mad > 0:
            keep = np.abs(r - med) <= s.outlier * mad
            n_out = int(np.sum(~keep))
            r = r[keep]
    if r.size < 10:
        raise ExcitationError(
            f"{where}: only {r.size} samples where joint {k + 1} moves alone "
            f"(|qd| > {s.rest_velocity} rad/s); is it a single-joint log?"
        )
    segs = constant_velocity_segments(t_raw, qd_raw, s, log_index=i, order=cfg.order, where=where)
    rf = r_filt[mask]
    diag = LogDiagnostics(
        name=name,
        joint=k,
        dominance=ratio,
        samples=int(t.size),
        used=int(r.size),
        outliers=n_out,
        tau_um_mean=float(np.mean(r)),
        tau_um_std=float(np.std(r, ddof=1)),
        tau_um_std_filtered=float(np.std(rf, ddof=1)) if rf.size > 1 else math.nan,
        segments=len(segs),
    )
    return _LogResidual(name, k, r, n_out, M[mask], np.diff(t), segs, diag)


@dataclass
class _ProcessNoise:
    """``Q_p`` per joint and the statistics of :math:`\\tau_{um}` it comes from (the
    fields of :class:`KalmanTuning` of the same names, ``tau_um_`` dropped)."""

    Q_p: np.ndarray
    var: np.ndarray
    mean: np.ndarray
    samples: np.ndarray
    outliers: np.ndarray
    source: list[str]


def _process_noise(
    per_log: Sequence[_LogResidual],
    n: int,
    dt: float,
    fb_Q: np.ndarray | None,
    notes: list[str],
) -> _ProcessNoise:
    """``Q_p = var(tau_um) * dt`` per joint from the pooled residuals of the logs that
    move it, else the fallback; the remarks appended to ``notes``.

    Raises
    ------
    InputError
        A joint no log moves, without a fallback.
    """
    residuals: list[list[np.ndarray]] = [[] for _ in range(n)]
    used_logs: list[list[str]] = [[] for _ in range(n)]
    outliers = np.zeros(n, dtype=int)
    for lr in per_log:
        residuals[lr.joint].append(lr.residual)
        used_logs[lr.joint].append(lr.name)
        outliers[lr.joint] += lr.outliers
    var = np.full(n, np.nan)
    mean = np.full(n, np.nan)
    samples = np.zeros(n, dtype=int)
    q_src: list[str] = []
    Q_p = np.empty(n)
    missing = [j for j in range(n) if not residuals[j]]
    if missing and fb_Q is None:
        raise InputError(
            "tune kalman: no single-joint log moves joint(s) "
            f"{', '.join(str(j + 1) for j in missing)}; give one log per joint "
            "(or keep the config's values for those joints)"
        )
    for j in range(n):
        if residuals[j]:
            r = np.concatenate(residuals[j])
            var[j] = float(np.var(r, ddof=1))
            mean[j] = float(np.mean(r))
            samples[j] = r.size
            Q_p[j] = var[j] * dt
            q_src.append("logs")
        else:
            assert fb_Q is not None
            Q_p[j] = fb_Q[j]
            q_src.append("config")
            notes.append(f"joint {j + 1}: no single-joint log; Q_p kept from the config")
        if len(used_logs[j]) > 1:
            notes.append(
                f"joint {j + 1}: {len(used_logs[j])} logs pooled ({', '.join(used_logs[j])})"
            )
    return _ProcessNoise(Q_p, var, mean, samples, outliers, q_src)


@dataclass
class _VelocityNoise:
    """``R_qd`` per joint, the segments and samples behind it and where it came from
    (``"segments"``, ``"pooled"`` or ``"config"``)."""

    R_qd: np.ndarray
    segments: np.ndarray
    samples: np.ndarray
    source: list[str]


def _velocity_noise(
    segments: Sequence[Segment],
    n: int,
    s: KalmanTuningSettings,
    fb_R: np.ndarray | None,
    notes: list[str],
) -> _VelocityNoise:
    """``R_qd`` per joint: the pooled variance of its constant-velocity segments, else
    of every segment, else the fallback; the remarks appended to ``notes``.

    Raises
    ------
    ExcitationError
        No segment at all (and no fallback), or a zero variance.
    """
    n_seg = np.zeros(n, dtype=int)
    n_smp = np.zeros(n, dtype=int)
    R_qd = np.empty(n)
    r_src: list[str] = []
    num = np.zeros(n)
    for sg in segments:
        n_seg[sg.joint] += 1
        n_smp[sg.joint] += sg.n
        num[sg.joint] += (sg.n - 1) * sg.var
    den = n_smp - n_seg
    if not segments and fb_R is None:
        raise ExcitationError(
            "tune kalman: no constant-velocity segment in any log (a joint at "
            f">= {s.min_velocity} rad/s with |qdd| <= {s.max_acceleration} rad/s^2 for "
            f">= {s.min_duration} s); record one or relax the segment criteria"
        )
    pooled = float(num.sum() / den.sum()) if segments else math.nan
    for j in range(n):
        if n_seg[j]:
            R_qd[j] = num[j] / den[j]
            r_src.append("segments")
        elif segments:
            R_qd[j] = pooled
            r_src.append("pooled")
            notes.append(
                f"joint {j + 1}: no constant-velocity segment; R_qd = the pooled value of "
                f"{len(segments)} segments of other joints"
            )
        else:
            assert fb_R is not None
            R_qd[j] = fb_R[j]
            r_src.append("config")
            notes.append(f"joint {j + 1}: no constant-velocity segment; R_qd kept from the config")
    if np.any(R_qd <= 0):
        bad = [j + 1 for j in range(n) if R_qd[j] <= 0]
        raise ExcitationError(
            f"tune kalman: zero velocity variance on joint(s) {bad} (a quantised or "
            "noise-free velocity); R_qd must be > 0"
        )
    return _VelocityNoise(R_qd, n_seg, n_smp, r_src)


def config_fallback(observers: ObserversSection) -> dict[str, Any]:
    """``fallback`` of :func:`tune_kalman` from the ``[observers.kalman]`` table of the
    settings' ``[observers]`` section: its ``Q_p`` and ``R_qd``, else the
    :class:`~ursafe.observers.kalman.KalmanObserver` defaults (what an observer built
    from those settings would use)."""
    table = observers.table("kalman")
    sig = inspect.signature(KalmanObserver.__init__).parameters
    return {k: table.get(k, sig[k].default) for k in ("Q_p", "R_qd")}
