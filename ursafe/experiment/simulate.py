"""A simulated UR10e experiment (paper §2.1 step 4 and §3.2, without a robot).

A *truth* robot (the plant) tracks a reference motion in closed loop; the
controller only knows the *nominal* model (the URDF parameters). The run is
logged like the real robot, as an ``ursafe-log/1`` :class:`~ursafe.experiment.log.Log`.

Plant (paper Eq. 1, with the friction of Eq. 3 and a smooth sign)::

    M(q) qdd + C(q, qd) qd + g(q) + F(qd) = tau + tau_ext
    F(qd) = fv qd + fc tanh(qd / eps) + f0

with the standard parameters ``pi_truth`` = URDF link inertials + rotor
inertia ``J`` (on the diagonal of M) + friction ``fv, fc, f0`` + an optional
payload on the flange (:func:`ursafe.model.payload_params` added to link 6).
The motor torque ``tau`` is delivered by the drives, whose current is
``current = tau / K`` (the drive gains ``K`` of Eq. 9 and Table 2).

Controller (decentralised PID with nominal feed-forward, at the integration
rate, zero-order hold)::

    tau = Y(q_r, qd_r, qdd_r) pi_urdf + kp e + kd de + ki int(e),   e = q_r - q

Integration: ``"semi-implicit"`` (default; symplectic Euler with the friction
linearised implicitly, so the stiff ``tanh(qd/eps)`` is stable at 1 kHz) or
``"rk4"`` (classical Runge-Kutta, sub-stepped automatically when the friction
stiffness requires it; the external-force Jacobian is held over a step).

Sensors at the logging instants: encoder quantisation of ``q``, Gaussian
velocity and current noise, optional time-stamp jitter in steps of
``jitter_step`` (like the real logs' 2 ms steps). ``torque_target`` is the
manufacturer's model torque along the reference (the truth robot without
external forces) and ``current_target`` that torque over ``K``, so that
``K (I_target - I)`` is the paper's Eq. (38) baseline.
Ground truth: ``tau_ext = J_p(q)^T F`` and the ``collision`` labels, the
instantaneous plant acceleration ``qdd_true`` and the reference ``q_ref``,
``qd_ref``, ``qdd_ref``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError
from ursafe.experiment.collisions import Collision, collision_labels, external_torque
from ursafe.experiment.log import Log
from ursafe.experiment.plant import _integrate
from ursafe.model.payload import payload_attrs
from ursafe.settings.choices import FRICTIONS, INTEGRATORS

if TYPE_CHECKING:
    from ursafe.model.robot import Robot
    from ursafe.settings.pipeline import SimulationSection

N = 6
#: A reference motion: times (M,) -> (q, qd, qdd), each (M, 6).
Reference = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]

_VECTORS = (
    "drive_gains",
    "rotor_inertia",
    "viscous",
    "coulomb",
    "offset",
    "kp",
    "kd",
    "ki",
    "velocity_noise",
    "current_noise",
    "stribeck_fs",
    "friction_scale",
)


@dataclasses.dataclass(frozen=True)
class SimulationSettings:
    """The truth robot, controller and sensors (config section ``[simulation]``).

    Attributes
    ----------
    drive_gains : tuple of 6 float
        ``K`` [N m / A], current = motor torque / K (paper Table 2).
    rotor_inertia : tuple of 6 float
        Reflected rotor inertia ``J`` [kg m^2] (Table 2; joints 1 and 3 are
        not identifiable on their own, the default gives them physical values).
    viscous, coulomb, offset : tuple of 6 float
        Friction ``fv`` [N m s/rad], ``fc`` [N m], ``f0`` [N m] (Eq. 3, Table 2).
    friction_eps : float
        Smooth sign ``tanh(qd / eps)`` of the truth's Coulomb friction [rad/s].
    friction : str
        ``"tanh"``: ``fv qd + fc tanh(qd/eps) + f0``; ``"stribeck"``: the Coulomb level
        is ``fc + fs exp(-(qd/vs)^2)`` (a Stribeck curve, Gaz et al. 2018).
    stribeck_fs : tuple of 6 float
        Static-friction excess ``fs`` [N m] of the Stribeck truth.
    stribeck_vs : float
        Stribeck velocity ``vs`` [rad/s].
    kp, kd, ki : tuple of 6 float
        PID gains [N m/rad, N m s/rad, N m/(rad s)].
    integration_rate : float
        Integration and control rate [Hz] (>= 1000).
    integrator : str
        ``"semi-implicit"`` or ``"rk4"``.
    log_rate : float
        Logging rate [Hz] (500 = UR's RTDE; the real logs are ~100 Hz).
    encoder_bits : int
        Encoder resolution ``2 pi / 2**bits`` [rad].
    velocity_noise, current_noise : tuple of 6 float
        Standard deviation of the white noise on ``qd`` [rad/s] and ``current`` [A].
    jitter_step : float
        Time-stamp jitter step [s] (0 = none; 0.002 mimics the real logs).
    jitter_probability : float
        Probability that a sample is one jitter step early or late.
    friction_scale : tuple of 6 float
        Factor on the truth's viscous and Coulomb friction per joint: warm joints (a
        harmonic drive's friction falls by some 10-25 % as it warms up) are e.g. 0.8.
        The logged model of the run is unchanged; it is a *condition* of the plant.
    speed : float
        Speed override of the reference: ``q_r(speed t)`` (velocities times ``speed``,
        accelerations times ``speed**2``), as the pendant's speed slider does (0 < speed <= 2).
    payload_com : tuple of 3 float
        Payload centre of mass in the tool0 frame [m].
    payload_radius : float
        The payload's inertia is that of a solid sphere of this radius [m].
    seed : int
        Seed of the noise generator (deterministic runs).
    noise_free : bool
        No quantisation, noise or jitter (for consistency checks).
    """

    drive_gains: tuple[float, ...] = (10.0, 10.70, 8.46, 9.0, 9.48, 10.12)
    rotor_inertia: tuple[float, ...] = (3.7, 3.74, 1.0, 0.07, 0.23, 0.44)
    viscous: tuple[float, ...] = (21.25, 20.22, 10.38, 3.58, 2.49, 3.03)
    coulomb: tuple[float, ...] = (12.54, 13.27, 4.99, 2.0, 2.69, 2.30)
    offset: tuple[float, ...] = (0.20, -0.75, 0.20, 0.05, -0.01, 0.04)
    friction_eps: float = 0.01
    friction: str = "tanh"
    stribeck_fs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    stribeck_vs: float = 0.05
    kp: tuple[float, ...] = (30000.0, 50000.0, 13000.0, 400.0, 860.0, 1600.0)
    kd: tuple[float, ...] = (850.0, 1350.0, 350.0, 10.0, 23.0, 42.0)
    ki: tuple[float, ...] = (300000.0, 500000.0, 130000.0, 4000.0, 8600.0, 16000.0)
    integration_rate: float = 1000.0
    integrator: str = "semi-implicit"
    log_rate: float = 500.0
    encoder_bits: int = 20
    velocity_noise: tuple[float, ...] = (0.002, 0.002, 0.002, 0.003, 0.003, 0.003)
    current_noise: tuple[float, ...] = (0.06, 0.07, 0.035, 0.017, 0.015, 0.02)
    jitter_step: float = 0.0
    jitter_probability: float = 0.3
    friction_scale: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    speed: float = 1.0
    payload_com: tuple[float, ...] = (0.06, 0.04, 0.05)
    payload_radius: float = 0.05
    seed: int = 0
    noise_free: bool = False

    def __post_init__(self) -> None:
        where = "[simulation]"
        for name in _VECTORS:
            v = getattr(self, name)
            try:
                arr = tuple(float(x) for x in v)
            except (TypeError, ValueError):
                raise InputError(f"{where} {name}: expected 6 numbers, got {v!r}") from None
            if len(arr) != N or not all(math.isfinite(x) for x in arr):
                raise InputError(f"{where} {name}: expected 6 finite numbers, got {v!r}")
            if name != "offset" and any(x < 0 for x in arr):
                raise InputError(f"{where} {name}: values must be >= 0, got {v!r}")
            object.__setattr__(self, name, arr)
        if any(k <= 0 for k in self.drive_gains):
            raise InputError(f"{where} drive_gains must be > 0")
        com = tuple(float(x) for x in self.payload_com)
        if len(com) != 3 or not all(math.isfinite(x) for x in com):
            raise InputError(f"{where} payload_com: expected 3 finite numbers")
        object.__setattr__(self, "payload_com", com)
        checks = [
            ("friction_eps", self.friction_eps > 0, "> 0"),
            ("integration_rate", self.integration_rate >= 1000, ">= 1000 Hz"),
            ("log_rate", 0 < self.log_rate <= self.integration_rate, "in (0, integration_rate]"),
            ("encoder_bits", 1 <= int(self.encoder_bits) <= 64, "in 1..64"),
            ("jitter_step", 0 <= self.jitter_step < 0.5 / self.log_rate, "in [0, 0.5 / log_rate)"),
            ("jitter_probability", 0 <= self.jitter_probability <= 1, "in [0, 1]"),
            ("payload_radius", self.payload_radius >= 0, ">= 0"),
            ("stribeck_vs", self.stribeck_vs > 0, "> 0"),
            ("speed", 0 < self.speed <= 2, "in (0, 2]"),
        ]
        for name, ok, want in checks:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and ok):
                raise InputError(f"{where} {name} must be {want}, got {value!r}")
        if self.friction not in FRICTIONS:
            raise InputError(
                f"{where} friction must be one of {', '.join(FRICTIONS)}, got {self.friction!r}"
            )
        if self.integrator not in INTEGRATORS:
            raise InputError(
                f"{where} integrator must be one of {', '.join(INTEGRATORS)}, "
                f"got {self.integrator!r}"
            )

    @classmethod
    def from_config(cls, section: SimulationSection, **overrides: Any) -> SimulationSettings:
        """Settings of the ``[simulation]`` section; ``overrides`` win (validated).

        Raises
        ------
        InputError
            An override that is no setting, or a value out of range.
        """
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise InputError(
                f"[simulation]: unknown key(s) {', '.join(unknown)} "
                f"(known: {', '.join(sorted(known))})"
            )
        return cls(**{**{k: getattr(section, k) for k in known}, **overrides})

    def replace(self, **changes: Any) -> SimulationSettings:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict of every setting."""
        return {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()
        }


def truth_params(
    robot: Robot, settings: SimulationSettings, payload_mass: float = 0.0
) -> np.ndarray:
    """Standard parameters (84,) of the truth robot (paper Eq. 3 order).

    URDF inertials + ``J, fv, fc, f0`` of ``settings`` + the payload (a solid
    sphere of ``payload_radius`` at ``payload_com`` in tool0) added to link 6.
    Coulomb friction in this vector is the ``fc`` of ``fc tanh(qd / eps)``.
    """
    from ursafe.model import payload_params

    if not (math.isfinite(payload_mass) and payload_mass >= 0):
        raise InputError(f"payload mass must be finite and >= 0 kg, got {payload_mass}")
    pi = np.array(robot.pi_urdf, dtype=np.float64)
    per = pi.size // robot.n
    for i in range(robot.n):
        b = per * i
        pi[b + 10] = settings.rotor_inertia[i]
        pi[b + 11] = settings.viscous[i] * settings.friction_scale[i]
        pi[b + 12] = settings.coulomb[i] * settings.friction_scale[i]
        pi[b + 13] = settings.offset[i]
    if payload_mass > 0:
        inertia = 0.4 * payload_mass * settings.payload_radius**2 * np.eye(3)
        pp = payload_params(
            payload_mass,
            np.asarray(settings.payload_com),
            inertia,
            tool_R=robot.chain.tool_R,
            tool_p=robot.chain.tool_p,
        )
        last = per * (robot.n - 1)
        pi[last : last + 10] += pp
    return pi


def simulated_payload(settings: SimulationSettings, payload_mass: float) -> Any:
    """The :class:`~ursafe.model.payload.Payload` the simulator puts on the flange: a
    solid sphere of ``payload_radius`` at ``payload_com`` (None-like for mass 0)."""
    from ursafe.model.payload import Payload

    if payload_mass <= 0:
        return Payload(source="simulation")
    inertia = 0.4 * payload_mass * settings.payload_radius**2 * np.eye(3)
    return Payload(payload_mass, tuple(settings.payload_com), inertia, "simulation")


def stribeck_torque(s: SimulationSettings, qd: np.ndarray) -> np.ndarray:
    """The Stribeck excess ``fs exp(-(qd/vs)^2) tanh(qd/eps)`` of the truth (0 for tanh)."""
    qd = np.asarray(qd, dtype=float)
    if s.friction != "stribeck":
        return np.zeros_like(qd)
    fs = np.asarray(s.stribeck_fs) * np.asarray(s.friction_scale)
    return fs * np.exp(-((qd / s.stribeck_vs) ** 2)) * np.tanh(qd / s.friction_eps)


def _reference_grid(reference: Reference, t: np.ndarray) -> tuple[np.ndarray, ...]:
    try:
        out = reference(t)
    except Exception as exc:  # noqa: BLE001 - any failure of user code
        if isinstance(exc, InputError):
            raise
        raise InputError(f"the reference trajectory failed to evaluate: {exc}") from None
    if not isinstance(out, tuple | list) or len(out) != 3:
        raise InputError("the reference must return (q, qd, qdd)")
    arrs = []
    for name, a in zip(("q", "qd", "qdd"), out, strict=True):
        a = np.asarray(a, dtype=np.float64)
        if a.shape != (len(t), N):
            raise InputError(f"reference {name}: expected shape ({len(t)}, {N}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise InputError(f"reference {name}: non-finite values")
        arrs.append(a)
    return tuple(arrs)


def _chunked(fn: Callable[..., np.ndarray], *arrays: np.ndarray, chunk: int = 4096) -> np.ndarray:
    n = arrays[0].shape[0]
    parts = [fn(*(a[i : i + chunk] for a in arrays)) for i in range(0, n, chunk)]
    return np.concatenate(parts, axis=0)


def _log_indices(
    s: SimulationSettings, n_steps: int, rng: np.random.Generator | None
) -> np.ndarray:
    """Integration-step indices of the logging instants (jittered if asked)."""
    f = s.integration_rate
    duration = n_steps / f
    n_log = int(math.floor(duration * s.log_rate + 1e-9)) + 1
    t = np.arange(n_log) / s.log_rate
    if rng is not None and s.jitter_step > 0:
        u = rng.random(n_log)
        sgn = rng.choice(np.array([-1.0, 1.0]), size=n_log)
        t = t + np.where(u < s.jitter_probability, sgn * s.jitter_step, 0.0)
    idx = np.clip(np.rint(t * f).astype(np.int64), 0, n_steps)
    idx = np.unique(idx)  # strictly increasing; jitter < half a period keeps every sample
    return idx


def simulate(
    reference: Reference,
    duration: float,
    settings: SimulationSettings | None = None,
    payload_mass: float = 0.0,
    collisions: Sequence[Collision] = (),
    robot: Robot | None = None,
    progress: Callable[[str], None] | None = None,
    source: str = "simulated",
) -> Log:
    """Simulate the truth UR10e tracking ``reference`` for ``duration`` seconds.

    Parameters
    ----------
    reference : callable
        ``reference(t) -> (q, qd, qdd)`` for times ``t`` (M,), each (M, 6) —
        e.g. ``Trajectory.evaluate`` of an excitation trajectory (paper Eq. 4).
        The robot starts on the reference at ``t = 0``.
    duration : float
        Simulated time [s]; the log covers ``0 <= t <= duration``.
    settings : SimulationSettings, optional
        Truth robot, controller, sensors (default: the built-in values, the
        same as ``configs/ur10e.toml [simulation]``).
    payload_mass : float
        Payload on the flange [kg] (unknown to the controller).
    collisions : sequence of Collision
        External forces (:func:`ursafe.experiment.collisions.parse_collision`).
    robot : Robot, optional
        The model (default :func:`ursafe.model.load_robot`).
    progress : callable, optional
        Called with a progress line about every 10 % of long runs (>= 5 s).
    source : str
        The log's ``source`` attribute.

    Returns
    -------
    Log
        Measured ``t, q, qd, current`` plus ``current_target``,
        ``torque_target``, ground-truth ``tau_ext``, ``collision`` and the
        extras ``qdd_true``, ``q_ref``, ``qd_ref``, ``qdd_ref``; attribute
        ``simulation`` (JSON: settings, collisions, ``pi_truth``).

    Raises
    ------
    InputError
        Bad duration, settings, reference or collisions.
    """
    s = settings or SimulationSettings()
    robot, plant = _plant(reference, duration, s, payload_mass, collisions, robot, progress)
    return _measure(robot, s, plant, list(collisions), duration, payload_mass, source)


def _plant(
    reference: Reference,
    duration: float,
    s: SimulationSettings,
    payload_mass: float,
    collisions: Sequence[Collision],
    robot: Robot | None,
    progress: Callable[[str], None] | None,
) -> tuple[Robot, tuple[np.ndarray, ...]]:
    """Integrate the truth plant (no sensors): ``robot, (t_grid, q_r, qd_r, qdd_r, Q, QD,
    TAU, pi_true)``."""
    from ursafe.model import load_robot

    if not (isinstance(duration, int | float) and math.isfinite(duration) and duration > 0):
        raise InputError(f"simulation duration must be > 0 s, got {duration!r}")
    robot = robot if robot is not None else load_robot()
    collisions = list(collisions)
    for c in collisions:
        if c.t >= duration:
            raise InputError(
                f"collision '{c.spec()}' starts at t = {c.t:g} s, after the end of the run "
                f"({duration:g} s)"
            )
    f = s.integration_rate
    dt = 1.0 / f
    n_steps = max(1, int(round(duration * f)))
    t_grid = np.arange(n_steps + 1) * dt
    if s.speed != 1.0:  # the speed override: q_r(speed t)
        q_r, qd_r, qdd_r = _reference_grid(reference, t_grid * s.speed)
        qd_r, qdd_r = qd_r * s.speed, qdd_r * s.speed**2
    else:
        q_r, qd_r, qdd_r = _reference_grid(reference, t_grid)

    pi_nom = np.asarray(robot.pi_urdf, dtype=np.float64)
    pi_true = truth_params(robot, s, payload_mass)
    # nominal feed-forward on the whole reference, in one vectorised pass
    tau_ff = _chunked(lambda a, b, c: robot.inverse_dynamics(a, b, c, pi_nom), q_r, qd_r, qdd_r)

    Q, QD, TAU = _integrate(robot, s, pi_true, t_grid, q_r, qd_r, tau_ff, collisions, progress)
    return robot, (t_grid, q_r, qd_r, qdd_r, Q, QD, TAU, pi_true)


def simulate_seeds(
    reference: Reference,
    duration: float,
    settings: SimulationSettings,
    seeds: Sequence[int],
    payload_mass: float = 0.0,
    collisions: Sequence[Collision] = (),
    robot: Robot | None = None,
    source: str = "simulated",
) -> Iterator[Log]:
    """The logs of :func:`simulate` for several noise seeds, integrating the plant once.

    The sensor noise, quantisation and jitter are applied after the integration
    (the controller sees the true state), so runs that differ only in
    ``settings.seed`` share the plant's motion: each yielded log is identical to
    ``simulate(reference, duration, settings.replace(seed=seed), ...)``, at the cost
    of one integration for all of them (many collision-free runs of one task).
    """
    robot, plant = _plant(reference, duration, settings, payload_mass, collisions, robot, None)
    cache: dict[str, Any] = {}
    for seed in seeds:
        s = settings.replace(seed=int(seed))
        yield _measure(robot, s, plant, list(collisions), duration, payload_mass, source, cache)


def _measure(
    robot: Robot,
    s: SimulationSettings,
    plant: tuple[np.ndarray, ...],
    collisions: Sequence[Collision],
    duration: float,
    payload_mass: float,
    source: str,
    cache: dict[str, Any] | None = None,
) -> Log:
    """Sensors (noise, quantisation, jitter) and ground truth of an integrated plant.

    ``cache`` (a dict, filled on the first call) keeps the noise-free ground truth of
    the logged samples for later seeds with the same sample indices (no jitter).
    """
    t_grid, q_r, qd_r, qdd_r, Q, QD, TAU, pi_true = plant
    n_steps = t_grid.size - 1
    rng = None if s.noise_free else np.random.default_rng(s.seed)
    idx = _log_indices(s, n_steps, rng)
    t = t_grid[idx]
    q, qd, tau = Q[idx], QD[idx], TAU[idx]
    K = np.asarray(s.drive_gains)

    if cache is not None and "idx" in cache and np.array_equal(cache["idx"], idx):
        tau_ext, labels = cache["tau_ext"].copy(), cache["labels"].copy()
        qdd_true, tau_target = cache["qdd_true"].copy(), cache["tau_target"].copy()
    else:
        tau_ext = external_torque(robot, collisions, t, q)
        labels = collision_labels(collisions, t)
        # the plant's instantaneous acceleration at the logged states (Eq. 1 solved for qdd)
        M = _chunked(lambda a: robot.mass_matrix(a, pi_true), q)
        h = _chunked(lambda a, b: robot.coriolis(a, b, pi_true), q, qd)
        g = _chunked(lambda a: robot.gravity(a, pi_true), q)
        fr = robot.friction(qd, pi_true, friction_eps=s.friction_eps) + stribeck_torque(s, qd)
        qdd_true = np.linalg.solve(M, (tau + tau_ext - h - g - fr)[..., None])[..., 0]
        # The controller's own target (like UR's target torque/current): the
        # manufacturer's model (the truth robot without external forces) along the
        # reference. K (I_target - I) is then the feedback effort, the paper's Eq. (38)
        # baseline detector.
        tau_target = _chunked(
            lambda a, b, c: robot.inverse_dynamics(a, b, c, pi_true, s.friction_eps),
            q_r[idx],
            qd_r[idx],
            qdd_r[idx],
        ) + stribeck_torque(s, qd_r[idx])
        if cache is not None:
            cache.update(
                idx=idx, tau_ext=tau_ext, labels=labels, qdd_true=qdd_true, tau_target=tau_target
            )
    current = tau / K
    q_meas, qd_meas, i_meas = q, qd, current
    if rng is not None:
        res = 2 * math.pi / 2 ** int(s.encoder_bits)
        q_meas = np.round(q / res) * res
        qd_meas = qd + rng.standard_normal(qd.shape) * np.asarray(s.velocity_noise)
        i_meas = current + rng.standard_normal(current.shape) * np.asarray(s.current_noise)

    meta = {
        "settings": s.to_dict(),
        "duration": float(duration),
        "payload_mass": float(payload_mass),
        "collisions": [c.to_dict() for c in collisions],
        "collision_specs": [c.spec() for c in collisions],
        "pi_truth": pi_true.tolist(),
        "truth_friction": "fv qd + fc tanh(qd / friction_eps) + f0"
        if s.friction == "tanh"
        else "fv qd + (fc + fs exp(-(qd / vs)^2)) tanh(qd / friction_eps) + f0",
        "controller": "tau = Y(q_r, qd_r, qdd_r) pi_urdf + kp e + kd de + ki int(e)",
    }
    return Log(
        t=t,
        q=q_meas,
        qd=qd_meas,
        current=i_meas,
        current_target=tau_target / K,
        torque_target=tau_target,
        tau_ext=tau_ext,
        collision=labels,
        extras={
            "qdd_true": qdd_true,
            "q_ref": q_r[idx],
            "qd_ref": qd_r[idx],
            "qdd_ref": qdd_r[idx],
        },
        robot=str(getattr(getattr(robot, "chain", None), "name", "") or "ur10e"),
        payload_mass=float(payload_mass),
        source=source,
        attrs={
            "simulation": json.dumps(meta),
            # what a UR controller records as payload_cog (tool-flange frame) and
            # payload_inertia (about the centre of mass)
            **payload_attrs(simulated_payload(s, payload_mass)),
        },
    )
