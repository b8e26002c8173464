"""The sections of the multi-stage runs and the connections: run, reproduce, evaluate,
fleet, simulate_fleet, live and ros."""

from __future__ import annotations

from dataclasses import dataclass

from ursafe.settings.choices import EVALUATE_THRESHOLDS, EVENT_FORMATS, LIVE_CLIENTS, ROS_EFFORTS
from ursafe.settings.core import Section, setting

__all__ = [
    "RunSection",
    "ReproduceSection",
    "EvaluateSection",
    "FleetSection",
    "SimulateFleetSection",
    "LiveSection",
    "RosSection",
]

_LINKS = (lambda x: 1 <= x <= 7, "in 1..7")
_COLLISIONS = (
    "hard:t=6.0,link=4,force=150,duration=0.03,dir=0,0,-1",
    "hard:t=9.0,link=3,force=200,duration=0.03,dir=1,0,0",
    "soft:t=5.0,link=6,force=60,duration=2.0,dir=0,1,0",
    "soft:t=12.0,link=3,force=80,duration=2.5,dir=0,0,1",
)


@dataclass(frozen=True)
class RunSection(Section):
    NAME = "run"
    DOC = "`ursafe run` (make run): thresholds and detection on simulated collisions."

    task_trajectory: str = setting("validation.json", "the robot's task (trajectories/)")
    free_runs: tuple[int, ...] = setting(
        (10, 11, 12), "noise seeds of the collision-free runs", ge=0
    )
    check_seed: int = setting(99, "one more collision-free run: false positives", ge=0)
    collisions: tuple[str, ...] = setting(_COLLISIONS, "one simulated run per collision (SPEC)")
    duration: float = setting(0.0, "run length (0 = the task trajectory's period)", unit="s", ge=0)


@dataclass(frozen=True)
class ReproduceSection(Section):
    NAME = "reproduce"
    DOC = "`ursafe reproduce` (simulated) and `ursafe reproduce-real` (the real logs)."

    task_trajectory: str = setting("validation.json", "the task (trajectories/)")
    free_runs: tuple[int, ...] = setting(
        (20, 21, 22), "noise seeds of the collision-free runs", ge=0
    )
    duration: float = setting(0.0, "run length (0 = one period of the task)", unit="s", ge=0)
    hard_collision: str = setting(
        "hard:t=8.0,link=4,force=150,duration=0.03,dir=0,0,-1", "a brick at the wrist"
    )
    soft_collision: str = setting(
        "soft:t=12.0,link=3,force=80,duration=2.5,dir=0,0,1", "a person's push"
    )
    free: tuple[str, ...] = setting((), "real: collision-free logs of the task thresholds")
    global_free: tuple[str, ...] = setting((), "real: + these logs for the global thresholds")
    hard: str = setting("", "real: the log of collisions at the wrist")
    soft: str = setting("", "real: the log of a person pushing the robot")


@dataclass(frozen=True)
class EvaluateSection(Section):
    NAME = "evaluate"
    DOC = "`ursafe evaluate`: Monte Carlo detection statistics on the simulator."

    collisions: int = setting(200, "simulated collisions", ge=1)
    seed: int = setting(0, "seed of the campaign", ge=0)
    trajectories: tuple[str, ...] = setting((), "empty: every committed trajectories/*.json")
    periods: int = setting(1, "run length in trajectory periods", ge=1)
    hard_fraction: float = setting(0.5, "share of hard collisions", ge=0, le=1)
    hard_force: tuple[float, ...] = setting((20.0, 300.0), "log-uniform range", unit="N", gt=0)
    soft_force: tuple[float, ...] = setting((10.0, 120.0), "log-uniform range", unit="N", gt=0)
    hard_duration: tuple[float, ...] = setting((0.01, 0.05), "range", unit="s", gt=0)
    soft_duration: tuple[float, ...] = setting((0.5, 2.5), "range", unit="s", gt=0)
    links: tuple[int, ...] = setting((2, 3, 4, 5, 6, 7), "links hit (7 = tool0)", check=_LINKS)
    point_spread: float = setting(
        0.05, "offset of the point of application per axis", unit="m", ge=0
    )
    start: float = setting(2.0, "first collision slot", unit="s", ge=0)
    slot: float = setting(6.0, "per collision", unit="s", gt=0)
    recovery: float = setting(
        2.5, "after a contact's tolerance window: events there are late", unit="s", ge=0
    )
    free_runs: int = setting(3, "collision-free runs per trajectory: thresholds", ge=1)
    check_runs: int = setting(1, "more collision-free runs per trajectory: false positives", ge=0)
    thresholds: str = setting("task", "task-specific, or global", choices=EVALUATE_THRESHOLDS)
    force_bins: int = setting(6, "force bins of the report", ge=1)
    false_alarm_rate: str = setting("", "'' = the margin rule; e.g. '1/h'")
    block: float = setting(0.0, "block length of the false-alarm fit", unit="s", ge=0)
    detectors: tuple[str, ...] = setting(
        ("momentum", "ndob", "ndob:beta=5", "filtered", "bandpass", "momentum@dynamic", "ur"),
        "the detectors compared",
    )
    dual: tuple[str, ...] = setting(("ndob,ndob:beta=5", "bandpass,ndob:beta=5"), "dual detectors")


@dataclass(frozen=True)
class FleetSection(Section):
    NAME = "fleet"
    DOC = "`ursafe fleet`: a fleet's logs replayed through detect on Dask."

    workers: int = setting(0, "local cluster processes (0 = one per usable core)", ge=0)
    group_size: int = setting(
        0, "logs of one robot per task (0 = about four tasks per worker)", ge=0
    )
    connect_timeout: float = setting(3.0, "to wait for a --scheduler to answer", unit="s", gt=0)
    format: str = setting("csv", "events table", choices=EVENT_FORMATS)


@dataclass(frozen=True)
class SimulateFleetSection(Section):
    NAME = "simulate_fleet"
    DOC = "`ursafe simulate-fleet`: a synthetic fleet; the arm is [simulation]."

    logs_per_robot: int = setting(3, "logs per arm", ge=1)
    duration: float = setting(30.0, "per log", unit="s", gt=0)
    free_duration: float = setting(40.0, "each arm's collision-free run", unit="s", gt=0)
    collisions_per_log: float = setting(1.5, "mean (Poisson), at most one per slot", ge=0)
    slot: float = setting(6.0, "per contact", unit="s", gt=0)
    hard_fraction: float = setting(0.5, "share of hard contacts", ge=0, le=1)
    hard_force: tuple[float, ...] = setting((80.0, 300.0), "log-uniform range", unit="N", gt=0)
    soft_force: tuple[float, ...] = setting((50.0, 150.0), "log-uniform range", unit="N", gt=0)
    links: tuple[int, ...] = setting((3, 4, 5, 6, 7), "links hit (7 = tool0)", check=_LINKS)
    perturbation: float = setting(
        0.1, "relative spread of J, fv, fc, f0, K between arms", ge=0, lt=1
    )
    model_error: float = setting(0.02, "relative std of each model's friction and gain error", ge=0)
    trajectories: tuple[str, ...] = setting(
        ("validation.json",), "arm i runs trajectories[i % len]"
    )
    log_rate: float = setting(0.0, "0 = [simulation] log_rate", unit="Hz", ge=0)
    start: str = setting("2026-01-05T06:00:00+00:00", "ISO 8601, every arm's first log")
    gap: float = setting(60.0, "between two logs of an arm", unit="s", ge=0)
    seed: int = setting(0, "seed of the fleet", ge=0)


@dataclass(frozen=True)
class LiveSection(Section):
    NAME = "live"
    DOC = "`ursafe monitor / record / fake-robot`: a running robot over RTDE."

    frequency: float = setting(
        500.0, "RTDE output frequency (e-Series 500, CB3 125)", unit="Hz", gt=0, le=500
    )
    client: str = setting(
        "socket", "socket (every sample) | ur_rtde (latest-sample getters)", choices=LIVE_CLIENTS
    )
    stall_timeout: float = setting(
        0.25, "without a new sample before the connection is checked", unit="s", gt=0
    )
    dashboard_port: int = setting(29999, "Dashboard server port", gt=0, lt=65536)
    fake_host: str = setting("127.0.0.2", "`ursafe fake-robot`: loopback address")


@dataclass(frozen=True)
class RosSection(Section):
    NAME = "ros"
    DOC = "`ursafe import BAG`: ROS 2 bags of UR's ROS 2 driver."

    joint_states_topic: str = setting("/joint_states", "the JointState topic")
    joint_names: tuple[str, ...] = setting(
        (
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint",
        ),
        "joint order",
    )
    effort: str = setting(
        "current", "the effort field holds current (A) or torque (N m)", choices=ROS_EFFORTS
    )
