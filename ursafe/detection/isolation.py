"""Collision isolation: the most distal link in contact, with its ambiguities.

A force :math:`F` on link ``k`` produces the external torque
:math:`\\tau_{ext} = J_c^T F`, whose entries after joint ``k`` are zero: joints
beyond the contact link feel nothing (Haddadin et al. 2017, "Robot Collisions: A
Survey on Detection, Isolation, and Identification"). The isolated link is
therefore the **last joint whose estimate is significant** during the event.

Significance test (per joint, independent of the detection threshold): with the
collision-free mean :math:`\\mu_i` and standard deviation :math:`\\sigma_i` of the
detector's estimate (stored in the thresholds file), joint ``i`` is *loaded* when

.. math::
    s_i = |\\hat\\tau_{d,i}(t^*) - \\mu_i| / \\sigma_i > z

at the event's peak :math:`t^*`, the sample of largest :math:`\\|(\\hat\\tau_d -
\\mu)/\\sigma\\|` (``[isolation] z``, 3 by default), **or** when it left its
detection band during the event (the band is the collision-free extreme: crossing it
is significant by construction, and it catches a joint whose torque peaks at another
instant of a long push while the robot moves and :math:`J_c` turns). One instant, not the maximum
over the event: every joint's external torque follows the same force profile
:math:`F(t)`, so the loaded joints peak together, while the maximum of pure noise over
a long push would exceed any fixed multiple of :math:`\\sigma` sooner or later. A
joint can be loaded without crossing its band (the band also covers the model error's
extremes). Joints after the isolated one with :math:`\\text{weak\\_z} < s_i \\le z`
are reported as a *weak signal*: the contact may be on a more distal link whose
torque there is below the noise (the wrist's small lever arms).

Ambiguity: a force whose line passes through joint ``k + 1``'s axis (or is parallel to
it) loads none of joints ``k + 1 ...``: a contact on link ``k + 1`` then looks like one
on link ``k``. The isolation says so when the torques of joints ``1..k`` at the
event's peak are explained, within ``z`` noise units, by a force applied on joint
``k + 1``'s axis (always so when ``k <= 3``: three force components fit three
torques). The isolated link is the most distal link *that must be* in contact, a
lower bound.

Assumptions: one contact at a time, the observer's estimate is the external torque
plus stationary noise of the collision-free statistics, and :math:`\\sigma_i`
describes that noise (it is the spread of the whole collision-free estimate, model
error included, so the test is conservative for joints with a large model error).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ursafe.errors import InputError
from ursafe.settings.choices import ISOLATION_SIGNALS

if TYPE_CHECKING:
    from ursafe.model.robot import Robot
    from ursafe.observers import Observer
    from ursafe.observers.dynamics import DynamicsModel
    from ursafe.settings.detection import IsolationSection

__all__ = [
    "ISOLATION_LEAD",
    "IsolationSettings",
    "annotate_events",
    "decoupled_estimate",
    "decoupled_signals",
    "decoupled_statistics",
    "event_window",
    "model_kinematics",
    "isolate",
    "per_joint_filter",
]


#: seconds of samples before an event that its isolation reads: the decoupled estimate
#: and the force's NDOB (rates >= 5 1/s) forget their start within them
ISOLATION_LEAD = 1.0
#: the slowest ``rate`` / ``force_beta`` allowed: five time constants within the lead
MIN_RATE = 5.0 / ISOLATION_LEAD


@dataclass(frozen=True)
class IsolationSettings:
    """``[isolation]`` settings: ``z``, ``weak_z`` (noise units), ``contact_link``
    (1..n, n + 1 = tool0) and ``contact_point`` (link frame, [m]) of the force estimate,
    ``force_smooth`` [s] (centred average before its peak is taken)."""

    z: float = 3.0
    weak_z: float = 2.0
    contact_link: int = 7
    contact_point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    force_smooth: float = 0.1
    signal: str = "decoupled"
    rate: float = 30.0
    force_beta: float = 30.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.z) and self.z > 0):
            raise InputError(f"[isolation] z must be > 0, got {self.z}")
        if not (np.isfinite(self.weak_z) and 0 < self.weak_z <= self.z):
            raise InputError(f"[isolation] weak_z must be in (0, z], got {self.weak_z}")
        if not 1 <= int(self.contact_link) <= 7:
            raise InputError(f"[isolation] contact_link must be 1..7, got {self.contact_link}")
        slowest = MIN_RATE
        if not (
            np.isfinite(self.force_beta) and (self.force_beta == 0 or self.force_beta >= slowest)
        ):
            raise InputError(
                f"[isolation] force_beta must be 0 or >= {slowest:g} 1/s (its filter must "
                f"forget its start within the {ISOLATION_LEAD:g} s read before an event), "
                f"got {self.force_beta}"
            )
        if not (np.isfinite(self.rate) and self.rate >= slowest):
            raise InputError(
                f"[isolation] rate must be >= {slowest:g} 1/s (its filter must forget its start "
                f"within the {ISOLATION_LEAD:g} s read before an event), got {self.rate}"
            )
        if self.signal not in ISOLATION_SIGNALS:
            raise InputError(
                f"[isolation] signal must be 'decoupled' or 'estimate', got {self.signal!r}"
            )
        if not (np.isfinite(self.force_smooth) and self.force_smooth >= 0):
            raise InputError(f"[isolation] force_smooth must be >= 0, got {self.force_smooth}")
        p = tuple(float(v) for v in self.contact_point)
        if len(p) != 3 or not all(np.isfinite(p)):
            raise InputError("[isolation] contact_point must be 3 finite numbers")
        object.__setattr__(self, "contact_point", p)
        object.__setattr__(self, "contact_link", int(self.contact_link))

    @classmethod
    def from_config(cls, section: IsolationSection) -> IsolationSettings:
        """From the typed ``[isolation]`` section (checked against these bounds too)."""
        return cls(**{f.name: getattr(section, f.name) for f in fields(cls)})


def per_joint_filter(t: np.ndarray, r: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """First-order low-pass of each column of ``r`` at its own ``rate`` [1/s] (implicit
    Euler, :math:`\\rho_k = (\\rho_{k-1} + \\lambda\\Delta t\\, r_k)/(1 + \\lambda\\Delta t)`,
    :math:`\\rho_0 = r_0`)."""
    from ursafe.observers._recurrence import linear_recurrence

    x = np.asarray(r, dtype=float)
    N, n = x.shape
    if N < 2:
        return x.copy()
    h = np.diff(np.asarray(t, dtype=float))[:, None]
    c = 1.0 / (1.0 + h * np.asarray(rate, dtype=float)[None, :])
    a = np.ones((N, n))
    b = np.zeros((N, n))
    a[1:] = c
    b[1:] = (1.0 - c) * x[1:]
    return linear_recurrence(a, b, x[0].copy())


def decoupled_estimate(
    observer: Any,
    model: DynamicsModel,
    t: Any,
    q: Any,
    tau_hat: np.ndarray,
    rate: float,
    M: np.ndarray | None = None,
) -> np.ndarray | None:
    """The observer's estimate with its joints decoupled, or None when its gain does not
    couple the joints (or it is the Eq. 38 baseline).

    The disturbance :math:`r` is the estimate with the observer's filter undone
    (:meth:`~ursafe.observers.base.Observer.unfiltered`, for the NDOB Eq. 14 inverted,
    :func:`~ursafe.observers.ndob.ndob_unfiltered`); the decoupled estimate
    :math:`\\rho` is :math:`r` filtered again joint by joint at ``rate`` [1/s]
    (:func:`per_joint_filter`; ``[isolation] rate``): without the cross-coupling of
    :math:`L = YM^{-1}` that moves the estimates of the joints after a contact link during
    the transient, and at a bandwidth of the isolation's own, fast enough for a hard
    contact whatever the detector's.

    ``M``: the model's inertia along the log, when the caller has it (else computed).

    Returns
    -------
    (N, n) :math:`\\rho`, or None.
    """
    out = decoupled_signals(observer, model, t, q, tau_hat, rate, 0.0, M)
    return None if out is None else out[0]


def decoupled_signals(
    observer: Any,
    model: DynamicsModel,
    t: Any,
    q: Any,
    tau_hat: np.ndarray,
    rate: float,
    force_beta: float,
    M: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None] | None:
    """:func:`decoupled_estimate` and the estimate the force is solved from: that of an
    NDOB of rate ``force_beta`` (Eq. 21 with the observer's bounds) driven by the same
    disturbances (:func:`~ursafe.observers.ndob.ndob_refiltered`), None when
    ``force_beta`` is 0 or the gain is an LMI's (the force then uses the estimate).
    One inertia evaluation along the log for both. None when the gain does not couple
    the joints."""
    if observer is None or not observer.coupled:
        return None
    from ursafe.observers import LogTerms
    from ursafe.observers.ndob import ndob_refiltered

    qa = np.asarray(q, dtype=float)
    ta = np.asarray(t, dtype=float)
    x = np.asarray(tau_hat, dtype=float)
    if M is None:
        M = LogTerms(model, qa, np.zeros_like(qa), np.zeros_like(qa)).M
    r = cast("np.ndarray", observer.unfiltered(ta, x, M))
    rho = per_joint_filter(ta, r, np.full(qa.shape[1], float(rate)))
    force = None
    if force_beta > 0:
        Y = observer.gain_for(force_beta)
        if Y is not None:
            force = ndob_refiltered(ta, r, M, Y, x[0])
    return rho, force


def decoupled_statistics(rho: np.ndarray, rate: float) -> dict[str, Any]:
    """Collision-free ``mean``, ``std``, ``min`` and ``max`` of a decoupled estimate made
    at ``rate`` (the thresholds file's ``isolation`` entry)."""
    x = np.asarray(rho, dtype=float)
    return {
        "signal": "decoupled",
        "rate": float(rate),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
        "min": x.min(axis=0),
        "max": x.max(axis=0),
    }


def _axis_fit(robot: Robot, q: np.ndarray, r: np.ndarray, w: np.ndarray, k: int) -> float:
    """Weighted residual (noise units, RMS) of explaining ``r[:k]`` by a force on joint
    ``k + 1``'s axis (the origin of link ``k + 1``'s frame)."""
    J = np.asarray(robot.point_jacobian(q, k + 1, np.zeros(3)))[:, :k]  # (3, k)
    A = J.T * w[:k, None]
    b = r[:k] * w[:k]
    F, *_ = np.linalg.lstsq(A, b, rcond=None)
    res = A @ F - b
    return float(np.sqrt(np.mean(res**2))) if k > 3 else 0.0


def isolate(
    tau_hat: np.ndarray,
    mean: np.ndarray,
    std: np.ndarray,
    settings: IsolationSettings | None = None,
    robot: Robot | None = None,
    q_peak: np.ndarray | None = None,
    crossed: Sequence[int] = (),
) -> dict[str, Any]:
    """Isolate the contact link of one event (see the module docstring).

    Parameters
    ----------
    tau_hat : (N, n) the detector's estimate over the event window.
    mean, std : (n,) collision-free mean and standard deviation of that estimate.
    settings : test levels. robot, q_peak : kinematics and the configuration at the
        event's peak, for the axis ambiguity (skipped without them).
    crossed : 1-based joints that left their detection band during the event (loaded
        whatever their value at the peak).

    Returns
    -------
    dict
        ``link`` (1..n, None if no joint is significant), ``significance`` (s_i per
        joint), ``loaded`` (joints with s_i > z), ``weak`` (joints after ``link`` with
        weak_z < s_i <= z), ``alternatives`` (more distal links that cannot be
        excluded), ``ambiguity`` (sentences), ``z``.
    """
    st = settings or IsolationSettings()
    x = np.atleast_2d(np.asarray(tau_hat, dtype=float))
    mu = np.asarray(mean, dtype=float)
    sd = np.maximum(np.asarray(std, dtype=float), 1e-9)
    n = x.shape[1]
    if x.shape[0] == 0:
        raise InputError("isolation: empty event window")
    dev = (x - mu) / sd
    kpk = int(np.argmax(np.linalg.norm(dev, axis=1)))
    s = np.abs(dev[kpk])
    loaded = sorted({int(i) + 1 for i in np.flatnonzero(s > st.z)} | {int(j) for j in crossed})
    link = max(loaded) if loaded else None
    notes: list[str] = []
    alternatives: list[int] = []
    weak: list[int] = []
    if link is None:
        notes.append(f"no joint above {st.z:g} sigma: the contact link is not isolated")
    else:
        weak = [j for j in range(link + 1, n + 1) if st.weak_z < s[j - 1] <= st.z]
        if weak:
            alternatives.append(max(weak))
            notes.append(
                f"weak signal on joint(s) {', '.join(map(str, weak))} "
                f"({', '.join(f'{s[j - 1]:.1f}' for j in weak)} sigma): the contact may be on "
                f"link {max(weak)}"
            )
        if link < n and robot is not None and q_peak is not None:
            chi = _axis_fit(robot, np.asarray(q_peak, dtype=float), (x[kpk] - mu), 1.0 / sd, link)
            if chi <= st.z:
                if link + 1 not in alternatives:
                    alternatives.append(link + 1)
                notes.append(
                    f"a force on link {link + 1} whose line passes through joint {link + 1}'s "
                    f"axis gives the same torques (fit residual {chi:.1f} sigma)"
                )
    return {
        "link": link,
        "significance": [round(float(v), 3) for v in s],
        "loaded": loaded,
        "crossed": sorted(int(j) for j in crossed),
        "weak": weak,
        "alternatives": sorted(alternatives),
        "ambiguity": notes,
        "z": st.z,
    }


def model_kinematics(model: DynamicsModel) -> Robot:
    """The kinematics (:class:`~ursafe.model.robot.Robot`) of a dynamics model: its own
    (``RobotDynamics.robot``) when it has one, else the default UR10e's."""
    robot = getattr(model, "robot", None)
    if robot is not None and hasattr(robot, "point_jacobian"):
        return robot
    from ursafe.model import load_robot

    return load_robot()


def event_window(e: Any, t: np.ndarray) -> np.ndarray:
    """Sample indices of an event: from its first joint's crossing to its end (at least
    the sample of its start)."""
    t0 = min([e.t_start, *e.joint_t_start.values()])
    sel = np.flatnonzero((t >= t0) & (t <= e.t_end))
    if sel.size == 0:
        sel = np.array([int(np.searchsorted(t, e.t_start).clip(0, t.size - 1))])
    return sel


def annotate_events(
    events: Sequence[Any],
    t: np.ndarray,
    q: np.ndarray,
    estimates: dict[str, np.ndarray],
    thresholds: dict[str, Any],
    robot: Robot,
    settings: IsolationSettings | None = None,
    observers: Mapping[str, Observer | None] | None = None,
    model: DynamicsModel | None = None,
    cache: dict[Any, Any] | None = None,
) -> None:
    """Add ``isolation`` and ``force`` to each event, in place.

    The estimate used is that of the event's detector; for a combined event
    (``A+B``) its first member's, with that member's own band for the crossed joints
    (static bounds; the static bounds of the same data for dynamic thresholds).
    For an observer whose gain couples the joints (the NDOB) the test and the force use
    its decoupled estimate (:func:`decoupled_estimate`, ``[isolation] signal =
    "decoupled"``, the default) with that signal's own collision-free statistics and
    extremes (the thresholds file's ``isolation``), when ``observers`` and ``model``
    are given and the file has them; otherwise the estimate itself. ``cache``: a dict
    (``(label, first, end, rate, force_beta)`` -> :func:`decoupled_signals` over those
    samples of this log) kept by a caller that annotates events of the same log in
    several calls.
    Detectors without collision-free statistics (thresholds files made before they
    were recorded) get ``None`` and a reason.
    """
    from ursafe.detection.force import estimate_force

    st = settings or IsolationSettings()
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    # decoupled estimate and force signal per detector, computed once
    rho: dict[Any, Any] = {} if cache is None else cache
    for e in events:
        lab = e.observer if e.observer in estimates else e.observer.split("+")[0]
        th = thresholds.get(lab)
        if lab not in estimates or th is None or getattr(th, "noise_std", None) is None:
            e.isolation = {"link": None, "reason": f"no collision-free statistics for {lab!r}"}
            e.force = None
            continue
        sel = event_window(e, t)
        est = estimates[lab][sel]
        fsig, force_mu, force_from = est, th.noise_mean, "estimate"
        mu, sd, lo, hi = th.noise_mean, th.noise_std, th.lower, th.upper
        stats = getattr(th, "isolation", None)
        obs = (observers or {}).get(lab)
        used = "estimate"
        if st.signal == "decoupled" and stats is not None and obs is not None and model is not None:
            # over the event and ISOLATION_LEAD s before it (the filters settle there)
            i0 = int(np.searchsorted(t, t[sel[0]] - ISOLATION_LEAD))
            i1 = int(sel[-1]) + 1
            key = (lab, i0, i1, float(stats["rate"]), st.force_beta)
            if key not in rho:
                rho[key] = decoupled_signals(
                    obs, model, t[i0:i1], q[i0:i1], estimates[lab][i0:i1], stats["rate"],
                    st.force_beta,
                )  # fmt: skip
            dec = rho[key]
            if dec is not None:
                used = "decoupled"
                est = dec[0][sel - i0]
                if dec[1] is not None:  # a first-order filter keeps r's collision-free mean
                    fsig, force_mu = dec[1][sel - i0], stats["mean"]
                    force_from = f"ndob beta={st.force_beta:g}"
                mu, sd = stats["mean"], stats["std"]
                lo = stats["min"] - th.margin * np.abs(stats["min"]) - th.abs_margin
                hi = stats["max"] + th.margin * np.abs(stats["max"]) + th.abs_margin
        kpk = sel[int(np.argmax(np.linalg.norm((est - mu) / np.maximum(sd, 1e-9), axis=1)))]
        # joints out of the *used* detector's own (static) band in the window: a combined
        # event's joints also hold the other members' crossings of their own bands
        crossed = [int(j) + 1 for j in np.flatnonzero(((est > hi) | (est < lo)).any(0))]
        kin = robot is not None and robot.n == est.shape[1] == q.shape[1]
        iso = isolate(est, mu, sd, st, robot if kin else None, q[kpk], crossed=crossed)
        iso["detector"] = lab
        iso["signal"] = used
        e.isolation = iso
        if not kin:  # the kinematics do not match the log (another robot)
            e.force = None
            continue
        # the force: for an NDOB, from the estimate of an NDOB of rate force_beta on the
        # same disturbances (the slow observer's coupled transient turns the torque vector
        # the solve sees); otherwise from the estimate itself
        tau_res = fsig - force_mu
        fe = estimate_force(robot, q[sel], tau_res, st.contact_link, st.contact_point, None, t[sel])
        summ = fe.summary(st.force_smooth)
        n = robot.n
        m = min(st.contact_link, n)
        summ["valid"] = iso["link"] is not None and (iso["link"] >= m or m in iso["alternatives"])
        if not summ["valid"]:
            summ["note"] = (
                f"isolated link {iso['link']} is before the contact link "
                f"{m}: the force at the given point does not apply"
            )
        summ["detector"] = lab
        summ["signal"] = force_from
        e.force = summ
