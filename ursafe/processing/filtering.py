"""Step 5 of the identification (paper §2.1, §3.2): data processing.

* zero-phase Butterworth low-pass (second-order sections, forward-backward, the
  MATLAB ``filtfilt`` of the paper) of velocities and currents;
* accelerations by central differences on the real, non-uniform time stamps,
  then zero-phase filtered;
* trimming of the start and end (filter transients, the robot still at rest);
* optional decimation.

The processed log keeps the raw ``q``, ``qd``, ``current`` and adds the
datasets ``qd_filtered``, ``current_filtered`` (and ``torque_filtered`` when the
log measures torque), ``qdd``, plus a root attribute ``processed`` with the
settings as JSON (see docs/log-format.md).
"""

from __future__ import annotations

import functools
import json
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.interpolate
import scipy.signal

from ursafe.errors import ExcitationError, InputError
from ursafe.experiment.log import Log

if TYPE_CHECKING:
    from ursafe.settings.pipeline import ProcessingSection


@dataclass
class ProcessingConfig:
    """Settings of :func:`process`; the paper's defaults (order 5, ~7.5 / 10 Hz at 100 Hz).

    Attributes
    ----------
    order : Butterworth order
    velocity_cutoff : Hz, low-pass of qd and qdd
    current_cutoff : Hz, low-pass of the currents (and torques)
    trim_start, trim_end : s removed at each end after filtering
    resample : filter on a uniform grid (1 / median dt): the signals are interpolated
        onto it (cubic), filtered and differentiated there and interpolated back to the
        log's own time stamps. Filtering jittered samples as if uniform (MATLAB's
        filtfilt on the raw log) biases the result by ~1-3 % on the real UR logs.
    trim_rest : also drop the stand-still before the first and after the last motion
        (all |qd_filtered| below ``rest_velocity``)
    rest_velocity : rad/s, the stand-still threshold
    decimate : keep every k-th sample (1 = all)
    """

    order: int = 5
    velocity_cutoff: float = 7.5
    current_cutoff: float = 10.0
    trim_start: float = 1.0
    trim_end: float = 1.0
    resample: bool = True
    trim_rest: bool = True
    rest_velocity: float = 0.02
    decimate: int = 1

    @staticmethod
    def from_dict(d: dict[str, Any] | None) -> ProcessingConfig:
        d = dict(d or {})
        known = {f for f in ProcessingConfig.__dataclass_fields__}
        unknown = set(d) - known
        if unknown:
            raise InputError(f"[processing] config: unknown keys {sorted(unknown)}")
        return ProcessingConfig(**d)

    @staticmethod
    def from_section(section: ProcessingSection | None) -> ProcessingConfig:
        """The settings of the config's ``[processing]`` section (None: the defaults)."""
        return ProcessingConfig.from_dict(None if section is None else section.to_mapping())


def lowpass(
    x: np.ndarray, fs: float, cutoff: float, order: int, where: str = "signal"
) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 (``sosfiltfilt``)."""
    nyq = fs / 2.0
    if not 0 < cutoff < nyq:
        raise InputError(
            f"{where}: cut-off {cutoff} Hz must lie in (0, {nyq:.3g}) Hz"
            f" for a sampling rate of {fs:.3g} Hz"
        )
    sos = _butter_sos(int(order), float(cutoff / nyq)).copy()  # sosfilt wants it writable
    padlen = 3 * (2 * len(sos) + 1)
    if x.shape[0] <= padlen:
        raise InputError(f"{where}: {x.shape[0]} samples are too few to filter (need > {padlen})")
    return scipy.signal.sosfiltfilt(sos, x, axis=0)


@functools.lru_cache(maxsize=64)
def _butter_sos(order: int, wn: float) -> np.ndarray:
    """The Butterworth design of :func:`lowpass` (cached: the transition search filters
    thousands of columns with the same few designs)."""
    sos = scipy.signal.butter(order, wn, output="sos")
    sos.setflags(write=False)  # a shared cached array; lowpass passes a copy on
    return sos


def central_difference(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """dx/dt by second-order central differences on non-uniform time stamps."""
    return np.gradient(x, t, axis=0, edge_order=2)


def sampling_rate(t: np.ndarray) -> float:
    """Nominal sampling rate: 1 / median(dt)."""
    return float(1.0 / np.median(np.diff(t)))


def process(log: Log, cfg: ProcessingConfig | None = None, where: str = "log") -> Log:
    """Filter, differentiate, trim and decimate a raw log (paper §3.2 processing)."""
    cfg = cfg or ProcessingConfig()
    if cfg.decimate < 1:
        raise InputError(f"[processing] decimate must be >= 1, got {cfg.decimate}")
    t = np.asarray(log.t, dtype=float)
    need = max(10, 3 * (2 * int(cfg.order) + 1) + 1)  # filtfilt's padding, both ends
    if t.size < need:
        raise InputError(
            f"{where}: {t.size} sample(s); processing with a order-{cfg.order} filter needs "
            f"at least {need}"
        )
    fs = sampling_rate(t)
    if cfg.resample:
        grid = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * fs)) + 1) / fs
    else:
        grid = t

    def on_grid(x: np.ndarray) -> np.ndarray:
        if not cfg.resample:
            return np.asarray(x, dtype=float)
        return scipy.interpolate.CubicSpline(t, x, axis=0)(grid)

    def back(x: np.ndarray) -> np.ndarray:
        if not cfg.resample:
            return x
        return scipy.interpolate.CubicSpline(grid, x, axis=0)(t)

    qd_g = lowpass(on_grid(log.qd), fs, cfg.velocity_cutoff, cfg.order, f"{where}: qd")
    cur_f = back(
        lowpass(on_grid(log.current), fs, cfg.current_cutoff, cfg.order, f"{where}: current")
    )
    qdd = central_difference(grid, qd_g)
    qdd = back(lowpass(qdd, fs, cfg.velocity_cutoff, cfg.order, f"{where}: qdd"))
    qd_f = back(qd_g)
    extras = dict(log.extras)
    extras.update(qd_filtered=qd_f, current_filtered=cur_f, qdd=qdd)
    if log.torque is not None:
        extras["torque_filtered"] = back(
            lowpass(on_grid(log.torque), fs, cfg.current_cutoff, cfg.order, f"{where}: torque")
        )
    attrs = dict(log.attrs)
    attrs["processed"] = json.dumps({**asdict(cfg), "sampling_rate": fs})
    out = Log(
        t=log.t,
        q=log.q,
        qd=log.qd,
        current=log.current,
        current_target=log.current_target,
        torque_target=log.torque_target,
        torque=log.torque,
        tau_ext=log.tau_ext,
        collision=log.collision,
        extras=extras,
        robot=log.robot,
        payload_mass=log.payload_mass,
        source=log.source,
        attrs=attrs,
    )
    keep = (t >= t[0] + cfg.trim_start) & (t <= t[-1] - cfg.trim_end)
    if cfg.trim_rest:
        moving = np.flatnonzero(np.max(np.abs(qd_f), axis=1) > cfg.rest_velocity)
        if moving.size == 0:
            raise ExcitationError(
                f"{where}: the robot never moves (max |qd| = {np.max(np.abs(qd_f)):.3g} rad/s"
                f" <= {cfg.rest_velocity} rad/s); set [processing] trim_rest = false for a"
                " static log"
            )
        keep &= (t >= t[moving[0]]) & (t <= t[moving[-1]])
    idx = np.flatnonzero(keep)[:: cfg.decimate]
    if idx.size < 10:
        raise InputError(
            f"{where}: only {idx.size} samples remain after trimming"
            f" {cfg.trim_start} s + {cfg.trim_end} s of a {log.duration:.2f} s log"
        )
    return out.select(idx)


@dataclass
class Signals:
    """The signals the estimation uses: q, qd, qdd and current (filtered when available)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    current: np.ndarray
    torque: np.ndarray | None
    #: the unfiltered velocity (None when the log had no separate filtered one)
    qd_raw: np.ndarray | None = None
    #: (sampling rate, cut-off, order) of the current's low-pass, or None
    current_filter: tuple[float, float, int] | None = None

    def coulomb_velocity(self) -> np.ndarray:
        """The velocity at the current's bandwidth: the raw velocity through the current's
        low-pass (the filtered ``qd`` when the log records no raw one or no filter).

        The friction acts on the actual velocity; the current shows its response up to the
        current's cut-off, so a nonlinear friction term is formed from the velocity at
        that bandwidth (the narrower velocity filter would remove motion the current
        still shows, e.g. the ringing at a reversal).
        """
        cached = self.__dict__.get("_coulomb_velocity")
        if cached is not None:
            return cached
        if self.qd_raw is None or self.current_filter is None:
            v = np.asarray(self.qd)
        else:
            fs, fc, order = self.current_filter
            v = lowpass(np.asarray(self.qd_raw, dtype=float), fs, fc, order, "velocity")
        self.__dict__["_coulomb_velocity"] = v
        return v

    def filtered_like_current(self, x: np.ndarray) -> np.ndarray:
        """``x`` (N, ...) through the current's zero-phase low-pass (unchanged without one).

        A nonlinear function of the velocity (the Coulomb term) is filtered the way the
        current it is compared with was: ``lowpass(f(qd_raw))``, not ``f(lowpass(qd))``.
        """
        if self.current_filter is None:
            return x
        fs, fc, order = self.current_filter
        return lowpass(x, fs, fc, order, "Coulomb column")


def signals(log: Log, where: str = "log") -> Signals:
    """Pick the processed signals of a log; a raw log (no ``qdd``) is an error."""
    if "qdd" not in log.extras:
        raise InputError(f"{where}: not a processed log (no 'qdd'); run `ursafe process` first")
    qd = log.extras.get("qd_filtered", log.qd)
    cur = log.extras.get("current_filtered", log.current)
    tq = log.extras.get("torque_filtered", log.torque)
    raw = log.qd if "qd_filtered" in log.extras else None
    filt = None
    try:
        pr = json.loads(log.attrs.get("processed", "null"))
        if isinstance(pr, dict) and "current_filtered" in log.extras:
            filt = (float(pr["sampling_rate"]), float(pr["current_cutoff"]), int(pr["order"]))
    except (TypeError, ValueError, KeyError):
        filt = None
    return Signals(np.asarray(log.t), log.q, qd, log.extras["qdd"], cur, tq, raw, filt)
