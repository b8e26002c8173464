"""The plan of a Monte Carlo detection campaign on the simulator (``ursafe evaluate``).

What no single replay shows: how often each detector configuration detects a
collision, how fast, as a function of the force, and how often it fires without
one. A campaign draws ``collisions`` random collisions and simulates them on the
committed task trajectories (``trajectories/*.json``).

Design
------
1. **Thresholds.** Each trajectory is simulated ``free_runs`` times without
   collision (own noise seeds); every detector's thresholds come from those runs,
   per trajectory (``thresholds = "task"``, the paper's task-specific bounds) or from
   all of them together (``"global"``).
2. **False positives.** Each trajectory is simulated ``check_runs`` more times
   without collision (fresh noise seeds): every event there is a false positive.
3. **Collisions.** Runs of one trajectory period (``periods``) carry several
   collisions, one per *slot*: slot ``k`` covers ``[start + k slot, start + (k+1)
   slot)`` and its collision starts at a uniform time such that contact,
   ``tolerance`` and ``recovery`` fit in the slot, so collisions never overlap and
   each observer is back in its band before the next one. Runs cycle through the
   trajectories until ``collisions`` are placed; each run has its own noise seed.
   The collision-free stretches of these runs also count for the false-positive
   rate: an event starting outside every ``[t_on, t_off + tolerance + recovery]``
   is a false positive; one starting in ``(t_off + tolerance, t_off + tolerance +
   recovery]`` is a *late* event (the observer's reaction to the end of the
   contact, e.g. the band-pass undershoot), counted separately and excluded,
   with that window, from the collision-free time.

Each collision (drawn in this order from ``numpy.random.default_rng(seed)``): kind
``hard`` with probability ``hard_fraction``; peak force log-uniform in
``hard_force`` / ``soft_force`` [N]; duration uniform in ``hard_duration`` /
``soft_duration`` [s]; start time in its slot; link uniform in ``links`` (7 =
tool0); point of application uniformly along the link (from its frame's origin to
the next joint) plus a uniform offset of up to ``point_spread`` [m] per axis;
direction uniform on the sphere; soft pushes ramp over a uniform 1/4 to 1/2 of
their duration. Ground truth: the simulator's ``collision`` labels and
``tau_ext``. A detector detects a collision if one of its events starts in
``[t_on, t_off + tolerance]`` (:func:`~ursafe.detection.events.evaluate`); the
delay is from ``t_on`` (contact start) to the causal detection instant
(``min_samples`` debounce included).

The same seed gives the same collisions, noise, events and numbers (timings
aside).

This module holds the settings and the plan (runs and collisions); the runs are
simulated and scored by :func:`ursafe.workflows.evaluate.run_campaign`, and reported
by :mod:`ursafe.workflows.evaluate_report`.

Detector configurations are spec strings (``momentum``, ``ndob:beta=5``,
``bandpass``, ``momentum@dynamic``, ``ur``) plus dual detectors ``FAST,SLOW``
(:func:`~ursafe.detection.specs.parse_dual`), reported as ``FAST+SLOW``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.config import number_pair
from ursafe.errors import InputError
from ursafe.settings.choices import EVALUATE_THRESHOLDS

if TYPE_CHECKING:
    from ursafe.model.robot import Robot
    from ursafe.settings.runs import EvaluateSection

__all__ = [
    "CAMPAIGN_SCHEMA",
    "CampaignSettings",
    "PlannedRun",
    "link_segment",
    "plan_campaign",
    "trajectory_files",
]

CAMPAIGN_SCHEMA = "ursafe-campaign/1"

DEFAULT_DETECTORS = (
    "momentum",
    "ndob",
    "ndob:beta=5",
    "filtered",
    "bandpass",
    "momentum@dynamic",
    "ur",
)
DEFAULT_DUAL = ("ndob,ndob:beta=5", "bandpass,ndob:beta=5")


@dataclass(frozen=True)
class CampaignSettings:
    """Settings of a campaign (config ``[evaluate]``; see the module docstring).

    Attributes
    ----------
    collisions : number of collisions. seed : seed of everything random.
    trajectories : trajectory files (names in ``trajectories/`` or paths);
        empty = every committed ``trajectories/*.json``.
    periods : run length in trajectory periods.
    hard_fraction : probability of a hard collision.
    hard_force, soft_force : peak force ranges [N] (log-uniform).
    hard_duration, soft_duration : contact duration ranges [s] (uniform).
    links : links a force may act on (1..6, 7 = tool0).
    point_spread : offset of the point of application [m] per axis.
    start : first slot start [s] (after the detection warm-up).
    slot : slot length [s]. recovery : post-contact window for late events [s].
    free_runs, check_runs : collision-free runs per trajectory for thresholds and for
        false positives.
    thresholds : ``"task"`` (per trajectory) or ``"global"``.
    force_bins : bins of the curves against force (log-spaced over each range).
    detectors : detector specs. dual : ``FAST,SLOW`` pairs.
    false_alarm_rate : ``""`` (the margin rule) or a rate such as ``"1/h"``: thresholds
        for that false-alarm rate per detector
        (:mod:`ursafe.detection.thresholds.false_alarm`; needs ``free_runs >= 10`` one-period
        blocks, or ``block`` [s] to cut the runs).
    """

    collisions: int = 200
    seed: int = 0
    trajectories: tuple[str, ...] = ()
    periods: int = 1
    hard_fraction: float = 0.5
    hard_force: tuple[float, float] = (20.0, 300.0)
    soft_force: tuple[float, float] = (10.0, 120.0)
    hard_duration: tuple[float, float] = (0.01, 0.05)
    soft_duration: tuple[float, float] = (0.5, 2.5)
    links: tuple[int, ...] = (2, 3, 4, 5, 6, 7)
    point_spread: float = 0.05
    start: float = 2.0
    slot: float = 6.0
    recovery: float = 2.5
    free_runs: int = 3
    check_runs: int = 1
    thresholds: str = "task"
    force_bins: int = 6
    detectors: tuple[str, ...] = DEFAULT_DETECTORS
    dual: tuple[str, ...] = DEFAULT_DUAL
    false_alarm_rate: str = ""
    block: float = 0.0

    def __post_init__(self) -> None:
        w = "[evaluate]"
        if str(self.false_alarm_rate).strip():
            from ursafe.detection.thresholds.false_alarm import parse_rate

            parse_rate(self.false_alarm_rate)
        if not (math.isfinite(float(self.block)) and float(self.block) >= 0):
            raise InputError(f"{w} block must be >= 0 s, got {self.block!r}")
        if not (isinstance(self.collisions, int) and self.collisions >= 1):
            raise InputError(f"{w} collisions must be an integer >= 1, got {self.collisions!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"{w} seed must be an integer >= 0, got {self.seed!r}")
        if not (isinstance(self.periods, int) and self.periods >= 1):
            raise InputError(f"{w} periods must be an integer >= 1, got {self.periods!r}")
        if not 0 <= float(self.hard_fraction) <= 1:
            raise InputError(f"{w} hard_fraction must be in [0, 1], got {self.hard_fraction!r}")
        for name in ("hard_force", "soft_force", "hard_duration", "soft_duration"):
            object.__setattr__(self, name, number_pair(getattr(self, name), f"[evaluate] {name}"))
        try:
            links = tuple(int(v) for v in self.links)
        except (TypeError, ValueError):
            raise InputError(f"{w} links: expected a list of 1..7, got {self.links!r}") from None
        if not links or any(not 1 <= v <= 7 for v in links):
            raise InputError(f"{w} links: expected a non-empty list of 1..7, got {self.links!r}")
        object.__setattr__(self, "links", links)
        for name in ("point_spread", "start", "recovery"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"{w} {name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("free_runs", "check_runs"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= (1 if name == "free_runs" else 0)):
                raise InputError(f"{w} {name} must be an integer >= 1 (check_runs >= 0), got {v!r}")
        if self.thresholds not in EVALUATE_THRESHOLDS:
            raise InputError(f"{w} thresholds must be 'task' or 'global', got {self.thresholds!r}")
        if not (isinstance(self.force_bins, int) and self.force_bins >= 1):
            raise InputError(f"{w} force_bins must be an integer >= 1, got {self.force_bins!r}")
        object.__setattr__(self, "trajectories", tuple(str(t) for t in self.trajectories))
        object.__setattr__(self, "detectors", tuple(str(d) for d in self.detectors))
        object.__setattr__(self, "dual", tuple(str(d) for d in self.dual))
        if not self.detectors and not self.dual:
            raise InputError(f"{w} no detector given")

    def check_slot(self, tolerance: float) -> None:
        """The slot must hold the longest contact, the tolerance and the recovery."""
        need = max(self.hard_duration[1], self.soft_duration[1]) + tolerance + self.recovery
        if self.slot <= need:
            raise InputError(
                f"[evaluate] slot = {self.slot:g} s is too short: the longest contact "
                f"({max(self.hard_duration[1], self.soft_duration[1]):g} s) + tolerance "
                f"({tolerance:g} s) + recovery ({self.recovery:g} s) need more than {need:g} s"
            )

    @classmethod
    def from_config(cls, section: EvaluateSection, **overrides: Any) -> CampaignSettings:
        """Settings from the typed ``[evaluate]`` section; ``overrides`` that are not None
        win.

        Detectors given without dual detectors run alone: the section's ``dual``
        pairs (which may name other detectors) are dropped.
        """
        values = {f.name: getattr(section, f.name) for f in dataclasses.fields(cls)}
        given = {k: v for k, v in overrides.items() if v is not None}
        unknown = sorted(set(given) - set(values))
        if unknown:
            raise InputError(f"[evaluate]: unknown key(s) {', '.join(unknown)}")
        for key in ("trajectories", "detectors", "dual", "links"):
            if key in given:
                v = given[key]
                if isinstance(v, str) or not isinstance(v, Sequence):
                    raise InputError(f"[evaluate] {key}: expected a list, got {v!r}")
                given[key] = tuple(v)
        values.update(given)
        if overrides.get("detectors") and overrides.get("dual") is None:
            values["dual"] = ()
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        return {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()
        }


# --------------------------------------------------------------------------- the plan


@dataclass
class PlannedRun:
    """One simulated run of the campaign."""

    name: str
    role: str  # "free" (thresholds), "check" (false positives) or "collision"
    trajectory: str
    seed: int
    duration: float
    collisions: list[int] = field(default_factory=list)  # indices into the plan


def trajectory_files(settings: CampaignSettings) -> list[Path]:
    from ursafe.config import TRAJECTORY_DIR

    if not settings.trajectories:
        files = sorted(TRAJECTORY_DIR.glob("*.json"))
        if not files:
            raise InputError(f"no trajectory in {TRAJECTORY_DIR}")
        return files
    out = []
    for name in settings.trajectories:
        p = Path(name).expanduser()
        if not p.is_file() and (TRAJECTORY_DIR / name).is_file():
            p = TRAJECTORY_DIR / name
        if not p.is_file():
            raise InputError(f"[evaluate] trajectory {name!r} not found (nor in {TRAJECTORY_DIR})")
        out.append(p)
    return out


def link_segment(robot: Robot, link: int) -> np.ndarray:
    """From link ``link``'s frame origin to the next joint (its frame), [m]."""
    n = robot.n
    if link < n:
        return np.asarray(robot.chain.joints[link].p, dtype=float)
    if link == n:
        return np.asarray(robot.chain.tool_p, dtype=float)
    return np.zeros(3)


def plan_campaign(
    settings: CampaignSettings,
    periods: dict[str, float],
    robot: Robot,
    tolerance: float,
) -> tuple[list[PlannedRun], list[Any]]:
    """The runs and the collisions of a campaign (deterministic for ``settings.seed``).

    Parameters
    ----------
    settings : the campaign. periods : trajectory name -> period [s] (in order).
    robot : the kinematic model (link geometry). tolerance : detection tolerance [s].

    Returns
    -------
    runs, collisions : :class:`PlannedRun` list and the
        :class:`~ursafe.experiment.collisions.Collision` of every index.
    """
    from ursafe.experiment.collisions import make_collision

    settings.check_slot(tolerance)
    rng = np.random.default_rng(settings.seed)
    names = list(periods)
    runs: list[PlannedRun] = []
    for role, count in (("free", settings.free_runs), ("check", settings.check_runs)):
        for name in names:
            for k in range(count):
                runs.append(
                    PlannedRun(
                        f"{role}-{Path(name).stem}-{k + 1}",
                        role,
                        name,
                        int(rng.integers(1, 2**31 - 1)),
                        settings.periods * periods[name],
                    )
                )
    slots = {
        n: int(math.floor((settings.periods * periods[n] - settings.start) / settings.slot))
        for n in names
    }
    usable = [n for n in names if slots[n] > 0]
    if not usable:
        raise InputError(
            f"[evaluate] no trajectory is long enough for one slot of {settings.slot:g} s "
            f"after start = {settings.start:g} s (periods: {periods})"
        )
    collisions: list[Any] = []
    r = 0
    while len(collisions) < settings.collisions:
        name = usable[r % len(usable)]
        duration = settings.periods * periods[name]
        run = PlannedRun(
            f"collision-{r + 1:03d}-{Path(name).stem}",
            "collision",
            name,
            int(rng.integers(1, 2**31 - 1)),
            duration,
        )
        for k in range(min(slots[name], settings.collisions - len(collisions))):
            hard = bool(rng.random() < settings.hard_fraction)
            kind = "hard" if hard else "soft"
            f_lo, f_hi = settings.hard_force if hard else settings.soft_force
            d_lo, d_hi = settings.hard_duration if hard else settings.soft_duration
            force = float(np.exp(rng.uniform(np.log(f_lo), np.log(f_hi))))
            dur = float(rng.uniform(d_lo, d_hi))
            s0 = settings.start + k * settings.slot
            latest = s0 + settings.slot - dur - tolerance - settings.recovery
            t_on = float(rng.uniform(s0, latest))
            link = int(settings.links[int(rng.integers(len(settings.links)))])
            frac = float(rng.random())
            offset = rng.uniform(-1.0, 1.0, 3) * settings.point_spread
            point = frac * link_segment(robot, link) + offset
            d = rng.standard_normal(3)
            d /= np.linalg.norm(d)
            rise = float(rng.uniform(0.25, 0.5)) * dur
            collisions.append(
                make_collision(
                    kind,
                    round(t_on, 6),
                    link,
                    round(force, 3),
                    round(dur, 6),
                    tuple(np.round(d, 6)),
                    tuple(np.round(point, 6)),
                    round(rise, 6) if not hard else None,
                )
            )
            run.collisions.append(len(collisions) - 1)
        runs.append(run)
        r += 1
    return runs, collisions
