"""The sections of the identification road: model, trajectory, simulation, import,
processing, estimation and identify (paper §2.1, §3.2).

Each class is one config section; its defaults are the built-in ``configs/ur10e.toml``
(a test checks that the two agree) and :mod:`ursafe.settings.core` turns the fields
into the config check and the JSON Schema.
"""

from __future__ import annotations

from dataclasses import dataclass

from ursafe.config import BUILTIN_ROBOTS
from ursafe.settings.choices import (
    CONSISTENCIES,
    DRIVE_GAIN_METHODS,
    ESTIMATION_METHODS,
    FRICTION_TERMS,
    FRICTION_TRANSITIONS,
    FRICTIONS,
    IDENTIFY_SOURCES,
    INTEGRATORS,
    OBJECTIVES,
)
from ursafe.settings.core import Section, setting

__all__ = [
    "ModelSection",
    "TrajectorySection",
    "SimulationSection",
    "ImportLimitsSection",
    "ImportSection",
    "ProcessingSection",
    "DriveGainPriorSection",
    "EstimationSection",
    "IdentifySection",
]

_PI = 3.141592653589793
_SLOW = (lambda x: x == 0 or x >= 1, "0 (none) or a factor of at least 1")


@dataclass(frozen=True)
class ModelSection(Section):
    NAME = "model"
    DOC = "The robot: a built-in arm or any URDF, and the base-parameter sampling."

    robot: str = setting(
        "ur10e", "a built-in arm (also selects configs/<robot>.toml)", choices=BUILTIN_ROBOTS
    )
    urdf: str = setting(
        "", "any other robot's URDF (a path or a name in configs/); '' = the robot's"
    )
    tip: str = setting("", "the link the chain ends at; '' = the end of the only moving chain")
    base_seed: int = setting(0, "seed of the random samples of the base-parameter QR", ge=0)
    base_samples: int = setting(50, "random samples of the base-parameter QR", ge=1)


@dataclass(frozen=True)
class TrajectorySection(Section):
    NAME = "trajectory"
    DOC = "The excitation trajectory and its optimisation (paper §2.1 Eq. 4, §3.2)."

    q_min: tuple[float, ...] = setting(
        (-_PI, -_PI, -_PI / 2, -_PI, -_PI / 2, -_PI / 2),
        "joint position lower limits",
        unit="rad",
        nonempty=True,
    )
    q_max: tuple[float, ...] = setting(
        (_PI, 0.0, _PI / 2, 0.0, _PI / 2, _PI / 2),
        "joint position upper limits",
        unit="rad",
        nonempty=True,
    )
    qd_max: tuple[float, ...] = setting(
        (1.57, 1.57, 1.57, 3.14, 3.14, 3.14),
        "joint speed limits",
        unit="rad/s",
        gt=0,
        nonempty=True,
    )
    qdd_max: tuple[float, ...] = setting(
        (2.5, 1.0, 1.0, 1.0, 1.0, 2.5),
        "joint acceleration limits of the design",
        unit="rad/s^2",
        gt=0,
        nonempty=True,
    )
    hard_qdd_max: float = setting(
        40.0, "export refuses a trajectory beyond it", unit="rad/s^2", gt=0
    )
    q0: tuple[float, ...] = setting(
        (0.0, -_PI / 2, 0.0, -_PI / 2, 0.0, 0.0), "start and end pose", unit="rad", nonempty=True
    )
    harmonics: int = setting(12, "Fourier harmonics N", ge=1, eq="Eq. 4")
    period: float = setting(30.0, "period T", unit="s", gt=0, eq="Eq. 4")
    objective: str = setting("cond", "the design criterion", choices=OBJECTIVES)
    seed: int = setting(0, "seed of the random starts", ge=0)
    restarts: int = setting(8, "seeded random feasible starts; the best is kept", ge=1)
    grid_dt: float = setting(0.1, "midpoint grid of W_b for cond", unit="s", gt=0)
    constraint_dt: float = setting(0.1, "grid of the linear limit constraints", unit="s", gt=0)
    check_dt: float = setting(0.01, "verification grid", unit="s", gt=0)
    margin: float = setting(0.005, "constraints use the limits shrunk by this fraction", ge=0, lt=1)
    init_fill: float = setting(0.6, "random starts use this fraction of the limits", gt=0, le=1)
    maxiter: int = setting(300, "SLSQP iterations per start and refinement round", ge=1)
    ftol: float = setting(1e-7, "SLSQP tolerance", gt=0)
    max_refine: int = setting(3, "re-solves with violating fine-grid instants added", ge=0)
    max_rounds: int = setting(10, "SLSQP restarted from its own result", ge=1)
    round_tol: float = setting(2e-3, "... until a round gains less than this in log cond", ge=0)
    workers: int = setting(0, "starts run in parallel processes (0: every usable core)", ge=0)
    prune: bool = setting(True, "stop a start that cannot beat the earlier starts")
    time_budget: float = setting(0.0, "wall time (0: none)", unit="s", ge=0)
    sweep_harmonics: tuple[int, ...] = setting(
        (5, 8, 10, 12, 15), "sweep grid of N", ge=1, nonempty=True
    )
    sweep_periods: tuple[float, ...] = setting(
        (20.0, 30.0, 40.0, 50.0), "sweep grid of T", unit="s", gt=0, nonempty=True
    )
    sweep_restarts: int = setting(1, "random starts per sweep point", ge=1)
    urscript_dt: float = setting(0.002, "speedj period of the URScript export", unit="s", gt=0)
    urscript_kp: float = setting(0.0, "position feedback added to the velocity", unit="1/s", ge=0)
    movej_speed: float = setting(0.3, "the initial movej to q0", unit="rad/s", gt=0)
    movej_acc: float = setting(0.5, "the initial movej's acceleration", unit="rad/s^2", gt=0)


@dataclass(frozen=True)
class SimulationSection(Section):
    NAME = "simulation"
    DOC = "The simulated truth robot, its controller and sensors (docs/simulation.md)."

    drive_gains: tuple[float, ...] = setting(
        (10.0, 10.70, 8.46, 9.0, 9.48, 10.12),
        "K: current = torque / K",
        unit="N m/A",
        gt=0,
        nonempty=True,
    )
    rotor_inertia: tuple[float, ...] = setting(
        (3.7, 3.74, 1.0, 0.07, 0.23, 0.44), "J", unit="kg m^2", ge=0, nonempty=True
    )
    viscous: tuple[float, ...] = setting(
        (21.25, 20.22, 10.38, 3.58, 2.49, 3.03), "fv", unit="N m s/rad", ge=0, nonempty=True
    )
    coulomb: tuple[float, ...] = setting(
        (12.54, 13.27, 4.99, 2.0, 2.69, 2.30), "fc", unit="N m", ge=0, nonempty=True
    )
    offset: tuple[float, ...] = setting(
        (0.20, -0.75, 0.20, 0.05, -0.01, 0.04), "f0", unit="N m", nonempty=True
    )
    friction_eps: float = setting(0.01, "truth Coulomb term fc tanh(qd / eps)", unit="rad/s", ge=0)
    friction: str = setting("tanh", "the truth's friction law", choices=FRICTIONS)
    stribeck_fs: tuple[float, ...] = setting(
        (0.0,) * 6, "Stribeck amplitudes (friction = stribeck)", unit="N m", nonempty=True
    )
    stribeck_vs: float = setting(0.05, "Stribeck velocity", unit="rad/s", gt=0)
    kp: tuple[float, ...] = setting(
        (30000.0, 50000.0, 13000.0, 400.0, 860.0, 1600.0),
        "controller position gain",
        unit="N m/rad",
        nonempty=True,
    )
    kd: tuple[float, ...] = setting(
        (850.0, 1350.0, 350.0, 10.0, 23.0, 42.0),
        "controller velocity gain",
        unit="N m s/rad",
        nonempty=True,
    )
    ki: tuple[float, ...] = setting(
        (300000.0, 500000.0, 130000.0, 4000.0, 8600.0, 16000.0),
        "controller integral gain",
        unit="N m/(rad s)",
        nonempty=True,
    )
    integration_rate: float = setting(1000.0, "integration and control", unit="Hz", ge=1000)
    integrator: str = setting("semi-implicit", "the integrator", choices=INTEGRATORS)
    log_rate: float = setting(500.0, "log sample rate (UR RTDE)", unit="Hz", gt=0)
    encoder_bits: int = setting(20, "q quantised to 2 pi / 2^bits", ge=1, le=64)
    velocity_noise: tuple[float, ...] = setting(
        (0.002, 0.002, 0.002, 0.003, 0.003, 0.003),
        "std of qd noise",
        unit="rad/s",
        ge=0,
        nonempty=True,
    )
    current_noise: tuple[float, ...] = setting(
        (0.06, 0.07, 0.035, 0.017, 0.015, 0.02),
        "std of current noise",
        unit="A",
        ge=0,
        nonempty=True,
    )
    jitter_step: float = setting(0.0, "time-stamp jitter step", unit="s", ge=0)
    jitter_probability: float = setting(
        0.3, "chance that a sample is one step early/late", ge=0, le=1
    )
    friction_scale: tuple[float, ...] = setting(
        (1.0,) * 6, "friction of the truth scaled (warm joints)", ge=0, nonempty=True
    )
    speed: float = setting(1.0, "the task's speed factor", gt=0, le=2)
    payload_com: tuple[float, ...] = setting(
        (0.06, 0.04, 0.05), "payload centre of mass in tool0", unit="m", nonempty=True
    )
    payload_radius: float = setting(
        0.05, "payload inertia: solid sphere of this radius", unit="m", ge=0
    )
    seed: int = setting(0, "noise seed", ge=0)
    noise_free: bool = setting(False, "no quantisation, noise or jitter")


@dataclass(frozen=True)
class ImportLimitsSection(Section):
    NAME = "import.limits"
    DOC = "A CSV row with |value| above these is skipped as implausible."

    t: float = setting(1e9, "controller time", unit="s", gt=0)
    q: float = setting(4 * _PI, "joint position", unit="rad", gt=0)
    qd: float = setting(20.0, "joint velocity", unit="rad/s", gt=0)
    current: float = setting(100.0, "current", unit="A", gt=0)
    current_target: float = setting(100.0, "target current", unit="A", gt=0)
    torque_target: float = setting(5000.0, "target torque", unit="N m", gt=0)
    torque: float = setting(5000.0, "torque", unit="N m", gt=0)
    extra: float = setting(1e6, "columns of unknown units", gt=0)


@dataclass(frozen=True)
class ImportSection(Section):
    NAME = "import"
    DOC = "`ursafe import`: CSV logs."

    limits: ImportLimitsSection = setting(ImportLimitsSection, "plausibility bounds")


@dataclass(frozen=True)
class ProcessingSection(Section):
    NAME = "processing"
    DOC = "Zero-phase Butterworth low-pass, accelerations, trimming (paper §3.2)."

    order: int = setting(5, "Butterworth order", ge=1, le=10, eq="§3.2")
    velocity_cutoff: float = setting(7.5, "velocity cut-off", unit="Hz", gt=0, eq="§3.2")
    current_cutoff: float = setting(10.0, "current cut-off", unit="Hz", gt=0, eq="§3.2")
    trim_start: float = setting(1.0, "removed at the start after filtering", unit="s", ge=0)
    trim_end: float = setting(1.0, "removed at the end", unit="s", ge=0)
    resample: bool = setting(True, "filter on a uniform grid")
    trim_rest: bool = setting(True, "also drop the stand-still before/after the motion")
    rest_velocity: float = setting(0.02, "stand-still threshold of trim_rest", unit="rad/s", ge=0)
    decimate: int = setting(1, "keep every k-th sample", ge=1)


@dataclass(frozen=True)
class DriveGainPriorSection(Section):
    NAME = "estimation.drive_gain_prior"
    DOC = "The prior of the drive gains the payload experiment cannot determine."

    nominal: tuple[float, ...] = setting(
        (10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232),
        "nominal drive gains (the paper's Table 2)",
        unit="N m/A",
        gt=0,
        nonempty=True,
    )
    rel_std: float = setting(0.1, "prior standard deviation / nominal", gt=0, le=0.5)
    drive_size: tuple[int, ...] = setting(
        (4, 4, 3, 2, 2, 2), "same-size drives share their scale", ge=1, nonempty=True
    )
    min_signal_ratio: float = setting(
        3.0, "payload signal ratio from which a gain is taken from data", gt=0
    )


@dataclass(frozen=True)
class EstimationSection(Section):
    NAME = "estimation"
    DOC = "Drive gains and the parameter estimate (paper §2.1 Eq. 5-8)."

    method: str = setting(
        "pc", "ols | wls | pc (physically consistent SDP)", choices=ESTIMATION_METHODS, eq="Eq. 8"
    )
    consistency: str = setting(
        "physical", "physical (Eq. 8) | semi-physical (Eq. 7)", choices=CONSISTENCIES, eq="Eq. 7-8"
    )
    friction_transition: str = setting(
        "auto",
        "each joint's Coulomb transition from the data, or friction_eps",
        choices=FRICTION_TRANSITIONS,
    )
    friction_terms: str = setting(
        "auto",
        "auto: friction terms beyond Eq. 3 kept per joint where they lower the held-out "
        "error; linear: Eq. 3 only; nonlinear: the single-joint runs' friction",
        choices=FRICTION_TERMS,
    )
    friction_eps: float = setting(0.02, "with fixed: tanh(qd/eps), 0: sign(qd)", unit="rad/s", ge=0)
    regularization: float = setting(
        1e-3, "pc: 2nd stage may raise the residual by this fraction", ge=0
    )
    drive_gain_method: str = setting("oe", "oe | sdp | ols | tls", choices=DRIVE_GAIN_METHODS)
    fixed_drive_gains: dict[str, float] | tuple[str, ...] = setting(
        {},
        "gains known beforehand: { 1 = 10.0 } (1-based joint) or ['1=10.0']",
        unit="N m/A",
        gt=0,
    )
    mass_bounds: float = setting(
        0.5, "SDPs: link masses within URDF mass (1 -+ this); 0 = none", ge=0
    )
    drive_gain_prior: DriveGainPriorSection = setting(DriveGainPriorSection, "the gain prior")


@dataclass(frozen=True)
class IdentifySection(Section):
    NAME = "identify"
    DOC = "`ursafe identify`: the simulated UR10e, or recorded logs."
    OPEN = True  # rows of named logs, other sources' keys: checked by the stage

    source: str = setting(
        "simulate", "simulate (the built-in simulated arm) or logs", choices=IDENTIFY_SOURCES
    )
    trajectory: str = setting("default.json", "identification trajectory (trajectories/)")
    validation_trajectory: str = setting("validation.json", "validation trajectory")
    periods: int = setting(1, "periods of the trajectory per run", ge=1)
    slow_run: float = setting(3.0, "+ one period this many times slower (0 = none)", check=_SLOW)
    payload_mass: float = setting(2.805, "the drive-gain run's payload", unit="kg", gt=0)
    payload_com: tuple[float, ...] = setting((), "its centre of mass in the flange frame", unit="m")
    data_dir: str = setting("", "logs: the folder of the relative log paths")
    identification: str | tuple[str, ...] = setting("", "logs: the identification run(s)")
    unloaded: str | tuple[str, ...] = setting("", "logs: the drive-gain run without the payload")
    loaded: str | tuple[str, ...] = setting("", "logs: the drive-gain run with the payload")
    validation: str | tuple[str, ...] = setting("", "logs: the validation run(s)")
    jointwise: tuple[str, ...] = setting((), "logs: single-joint runs (nonlinear friction)")
    rows: dict[str, tuple[int, ...]] = setting({}, "1-based inclusive row windows per named log")
