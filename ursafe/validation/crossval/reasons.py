"""Why a joint misses the cross-validation target: one line computed from the data.

For a joint whose identified-over-reference current RMS ratio exceeds the target, the
checks below are made on the evaluated run, in this order, and every one that holds
goes into the line (with its numbers); when none holds the line says "not reached"
with the two RMS values:

* **noise floor**: the target times the reference's RMS is below the current's noise
  floor on this run, so no model can reach it. The floor is the white-noise level
  of the raw current, ``sigma = 1.4826 MAD(diff(I)) / sqrt(2)`` (the first difference
  removes the slow motion signal), scaled to the processed current's band:
  ``sigma sqrt(2 f_c / f_s)`` for the current's cut-off ``f_c`` and sampling rate ``f_s``;
* **not excited**: the joint stands still (``|qd| < still_speed``) on most of the
  run's samples;
* **error at rest**: most of the identified model's squared current error falls on
  the samples where the joint stands still (the friction a velocity model cannot know);
* **outside the fit's range**: the run moves the joint faster than any of the runs
  the fold was fitted on;
* **an offset**: the error's mean carries a quarter or more of its square (a constant
  current neither the friction's ``f0`` nor gravity accounts for);
* **a slow error**: most of the squared error varies slower than ``SLOW_HZ``: it follows
  the posture (gravity, the mass parameters, offsets) or a held state (the friction
  while a joint stands still), not the motion's fast dynamics;
* **the same error**: the two models' errors on the joint are nearly the same signal
  (correlation above 0.9): what is left is neither model's, noise or an effect
  neither model has;
* **the reference is the better model here**: neither of the above, and the ratio is
  above 1.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.processing.filtering import Signals
    from ursafe.validation.crossval import CrossValSettings

#: a share above this counts as "most"
MOST = 0.5
#: a speed this much above the fit runs' maximum is outside their range
RANGE_MARGIN = 1.1
#: a correlation of the two models' errors above this: the same error
SAME = 0.9
#: an offset carrying this share of the squared error is named
OFFSET = 0.25
#: below this frequency [Hz] an error is "slow" (posture, not motion)
SLOW_HZ = 0.5


def noise_floor(log: Log, settings: CrossValSettings) -> np.ndarray:
    """Per-joint white-noise level [A] of the raw current in the processed current's band.

    Parameters
    ----------
    log : the raw :class:`ursafe.experiment.log.Log` (before any filtering)
    settings : :class:`ursafe.validation.crossval.CrossValSettings` (its ``processing``)
    """
    from ursafe.processing.filtering import sampling_rate

    cur = np.asarray(log.current, dtype=float)
    d = np.diff(cur, axis=0)
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    sigma = 1.4826 * mad / np.sqrt(2.0)
    fs = sampling_rate(np.asarray(log.t))
    fc = settings.processing.current_cutoff
    return sigma * np.sqrt(min(1.0, 2.0 * fc / fs))


def _slow_share(e: np.ndarray, t: np.ndarray) -> float:
    """Share of ``sum(e**2)`` in the part of ``e`` below :data:`SLOW_HZ` (0 if too short)."""
    from ursafe.processing.filtering import lowpass, sampling_rate

    if e.size < 64:
        return 0.0
    low = lowpass(e - e.mean(), sampling_rate(t), SLOW_HZ, 2, "error") + e.mean()
    return float(np.sum(low**2) / max(np.sum(e**2), 1e-300))


def diagnose(
    j: int,
    sig: Signals,
    err: np.ndarray,
    err_ref: np.ndarray,
    floor: float,
    train_speed: float,
    settings: CrossValSettings,
) -> str:
    """The reason line for joint ``j`` (0-based) of an evaluated run (see module doc).

    Parameters
    ----------
    sig : processed signals of the evaluated run
    err, err_ref : (N, n) current errors [A] of the identified and the reference model
    floor : the joint's noise floor [A] on this run (:func:`noise_floor`)
    train_speed : the largest |qd| of the joint in the runs the fold was fitted on
    """
    rms = float(np.sqrt(np.mean(err[:, j] ** 2)))
    ref = float(np.sqrt(np.mean(err_ref[:, j] ** 2)))
    ratio = rms / max(ref, 1e-12)
    target = settings.target
    qd = np.abs(np.asarray(sig.qd)[:, j])
    still = qd < settings.still_speed
    facts = []
    if target * ref <= floor:
        facts.append(
            f"{target:g} x the reference's {ref:.4f} A is below the current's noise floor"
            f" ({floor:.4f} A): not reachable on this run"
        )
    if still.mean() > MOST:
        facts.append(
            f"the run does not excite the joint: it stands still on {100 * still.mean():.0f} %"
            f" of the samples (|qd| < {settings.still_speed:g} rad/s)"
        )
    e2 = err[:, j] ** 2
    rest_share = float(e2[still].sum() / max(e2.sum(), 1e-300))
    if still.any() and rest_share > MOST:
        facts.append(
            f"{100 * rest_share:.0f} % of the squared error is at rest ({100 * still.mean():.1f} %"
            " of the samples): friction while the joint stands still"
        )
    mean = float(np.mean(err[:, j]))
    if mean**2 > OFFSET * max(rms**2, 1e-300):
        facts.append(
            f"an offset of {mean:+.4f} A carries {100 * mean**2 / rms**2:.0f} %"
            " of the squared error"
        )
    slow = _slow_share(err[:, j], np.asarray(sig.t))
    if slow > MOST:
        facts.append(
            f"{100 * slow:.0f} % of the squared error varies slower than {SLOW_HZ:g} Hz"
            " (it follows the posture or a held state, not the motion's fast dynamics)"
        )
    c = np.corrcoef(err[:, j], err_ref[:, j])[0, 1] if ref > 0 and rms > 0 else 0.0
    if c > SAME:
        facts.append(
            f"both models leave the same error (correlation {c:.2f}): noise or an effect"
            " neither model has"
        )
    vmax = float(qd.max())
    if vmax > RANGE_MARGIN * train_speed:
        facts.append(
            f"the run reaches |qd| = {vmax:.2f} rad/s, the fit runs only {train_speed:.2f}"
        )
    head = f"ratio {ratio:.2f} ({rms:.4f} A against {ref:.4f} A)"
    if facts:
        return f"{head}: " + "; ".join(facts)
    if ratio > 1:
        return f"{head}: not reached; the reference predicts this joint better on this run"
    return f"{head}: not reached; no cause found in the data (noise floor {floor:.4f} A)"
