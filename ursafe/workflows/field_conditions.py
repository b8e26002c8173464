"""Detection under production conditions on simulated arms: the check behind
docs/observers.md's "Drift" numbers and ``tests/workflows/test_field_conditions.py``.

Thresholds come from ONE unloaded, cold, nominal-speed collision-free run of the
task (``momentum``); the task is then replayed under another condition (friction
lower, another speed, a declared or undeclared payload) with a hard and a soft
collision at seeded times, the hard one within the first 5 s (the log starts in the
condition). :func:`measure_field_conditions` runs the matrix on three arms whose
truths are drawn from seeds, each identified with the default pipeline, and writes
``field-conditions.json`` (``python docs/tools/docnumbers.py --measure field-conditions``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CONDITIONS",
    "ARM_SEEDS",
    "arm_truth",
    "calibrate_arm",
    "run_condition",
    "summarise",
    "measure_field_conditions",
]

ROOT = Path(__file__).resolve().parents[2]
#: condition -> (simulation overrides, payload kg, declared, drift kind expected)
CONDITIONS: dict[str, tuple[dict[str, Any], float, bool, str | None]] = {
    "calibration": ({}, 0.0, True, None),
    "friction x0.75": ({"friction_scale": (0.75,) * 6}, 0.0, True, "friction"),
    "friction x0.9": ({"friction_scale": (0.9,) * 6}, 0.0, True, "friction"),
    "speed x0.7": ({"speed": 0.7}, 0.0, True, None),
    "speed x1.3": ({"speed": 1.3}, 0.0, True, None),
    "5 kg off-axis": ({"payload_com": (0.08, 0.06, 0.05)}, 5.0, True, None),
    "3 kg on-axis": ({"payload_com": (0.0, 0.0, 0.08)}, 3.0, True, None),
    "1 kg undeclared": ({"payload_com": (0.0, 0.0, 0.05)}, 1.0, False, "payload"),
    "3 kg undeclared": ({"payload_com": (0.05, 0.0, 0.05)}, 3.0, False, "payload"),
}
#: the seeds of the three arms of the matrix
ARM_SEEDS = (11, 12, 13)
#: length of each condition's run [s]
DURATION = 14.0


def arm_truth(seed: int) -> dict[str, list[float]]:
    """``[simulation]`` overrides of an arm drawn from ``seed``: viscous and Coulomb
    friction x U(0.7, 1.3), drive gains x U(0.9, 1.1), offsets + N(0, 0.1) per joint."""
    from ursafe.experiment import SimulationSettings

    d = SimulationSettings()
    r = np.random.default_rng(seed)
    return {
        "viscous": list(np.array(d.viscous) * r.uniform(0.7, 1.3, 6)),
        "coulomb": list(np.array(d.coulomb) * r.uniform(0.7, 1.3, 6)),
        "drive_gains": list(np.array(d.drive_gains) * r.uniform(0.9, 1.1, 6)),
        "offset": list(np.array(d.offset) + r.normal(0, 0.1, 6)),
    }


def calibrate_arm(model_path: str | Path, sim: dict[str, Any], seed: int = 101) -> dict[str, Any]:
    """The arm's model and thresholds from one 20 s collision-free run of the task
    (``trajectories/validation.json``), as an integrator fits them."""
    from ursafe.detection import DetectionSettings, build_thresholds, parse_spec, parse_thresholds
    from ursafe.estimation import load_model
    from ursafe.experiment import SimulationSettings, simulate
    from ursafe.settings import load_settings
    from ursafe.trajectory import load_trajectory

    config = load_settings()
    m = load_model(model_path)
    dyn, gains = m.dynamics(), m.drive_gains
    task = load_trajectory(ROOT / "trajectories" / "validation.json")
    base = SimulationSettings.from_config(config.simulation, **sim)
    settings = DetectionSettings.from_config(config)
    cal = simulate(task.evaluate, 20.0, base.replace(seed=seed))
    doc = build_thresholds(dyn, gains, [("cal", cal)], [parse_spec("momentum")], settings)
    th = parse_thresholds(json.loads(json.dumps(doc)))  # as a file would give it
    return {"dyn": dyn, "gains": gains, "task": task, "base": base, "th": th, "st": settings}


def run_condition(arm: dict[str, Any], name: str, seed: int) -> dict[str, Any]:
    """One run of condition ``name`` with a hard (150 N, 30 ms, link 4, at 1.5-5 s) and
    a soft (80 N, 2 s, link 3, at 7-10 s) collision at times drawn from ``seed``;
    returns ``detect``'s report (dict)."""
    from ursafe.detection import detect_log
    from ursafe.experiment import parse_collision, simulate

    over, mass, declared, _ = CONDITIONS[name]
    rng = np.random.default_rng(seed)
    t_hard, t_soft = rng.uniform(1.5, 5.0), rng.uniform(7.0, 10.0)
    cols = [
        parse_collision(f"hard:t={t_hard:.3f},link=4,force=150,duration=0.03,dir=0,0,-1"),
        parse_collision(f"soft:t={t_soft:.3f},link=3,force=80,duration=2.0,dir=0,0,1"),
    ]
    s = arm["base"].replace(seed=seed, **over)
    log = simulate(arm["task"].evaluate, DURATION, s, payload_mass=mass, collisions=cols)
    if not declared:  # a tool nobody told the controller about
        log.payload_mass = 0.0
        for k in ("payload_com", "payload_inertia"):
            log.attrs.pop(k, None)
    rep, _ = detect_log(arm["dyn"], arm["gains"], log, arm["th"], arm["st"], log_name=name)
    return rep.to_dict()


def summarise(rep: dict[str, Any]) -> dict[str, Any]:
    """What a condition's report says: the hard and soft delays [s] (None: missed),
    the false-positive events' times, the drift findings, the estimated payload mass."""
    ev = rep["ground_truth"]["per_detector"]["momentum"]
    findings = [f for d in rep["drift"] for f in d["findings"]]
    payload = (rep["drift"][0].get("payload") or {}) if rep["drift"] else {}
    return {
        "delays": [c["delay"] for c in ev["collisions"]],
        "false_positives": list(ev["false_positive_events"]),
        "drift": [{"kind": f["kind"], "t": f["t"], "size": f["size"]} for f in findings],
        "payload_mass": payload.get("mass"),
    }


def measure_field_conditions(out: str | Path) -> Path:
    """The matrix: every condition on each arm of :data:`ARM_SEEDS` (identified with the
    default pipeline); writes ``OUT/field-conditions.json``."""
    from ursafe.config import load_config
    from ursafe.io import write_json
    from ursafe.workflows import run_identify

    out = Path(out)
    runs = []
    for arm_seed in ARM_SEEDS:
        sim = arm_truth(arm_seed)
        cfg = load_config()
        cfg["simulation"].update(sim)
        res = run_identify(cfg, out / f"arm{arm_seed}", lambda m: None)
        arm = calibrate_arm(res.model_path, sim)
        for k, name in enumerate(CONDITIONS):
            s = summarise(run_condition(arm, name, seed=100 * arm_seed + k))
            runs.append({"arm": arm_seed, "condition": name, **s})
            print(f"arm {arm_seed} {name}: {s}", flush=True)
    target = out / "field-conditions.json"
    write_json(target, {"schema": "ursafe-field-conditions/1", "runs": runs})
    return target


#: conditions of :func:`false_alarm_under_conditions` (names of :data:`CONDITIONS`, and
#: a milder warm-up than the matrix's)
FALSE_ALARM_CONDITIONS: dict[str, tuple[dict[str, Any], float]] = {
    "calibration": ({}, 0.0),
    "friction x0.85": ({"friction_scale": (0.85,) * 6}, 0.0),
    "5 kg off-axis": ({"payload_com": (0.08, 0.06, 0.05)}, 5.0),
}


def false_alarm_under_conditions(
    model_path: str | Path,
    out: str | Path,
    rate: str = "1/10min",
    calib_periods: int = 30,
    unseen_periods: int = 180,
    run_periods: int = 10,
    seed: int = 5,
) -> Path:
    """The stated false-alarm rate against the measured one on unseen collision-free
    runs under production conditions: ``thresholds --false-alarm-rate RATE`` (blocks =
    the task period) on one unloaded, cold run of ``calib_periods`` periods, then
    ``detect`` (payload, drift and noise factor as always) on ``unseen_periods`` periods
    per condition of :data:`FALSE_ALARM_CONDITIONS`, in runs of ``run_periods``.
    Writes ``OUT/false-alarm-conditions.json`` (events, hours, measured and stated rate
    per condition)."""
    from ursafe.detection import (
        DetectionSettings,
        build_thresholds,
        detect_log,
        parse_spec,
        parse_thresholds,
    )
    from ursafe.detection.thresholds.false_alarm import parse_rate
    from ursafe.estimation import load_model
    from ursafe.experiment import SimulationSettings, simulate
    from ursafe.io import write_json
    from ursafe.settings import load_settings
    from ursafe.trajectory import load_trajectory

    out = Path(out)
    config = load_settings()
    m = load_model(model_path)
    dyn, gains = m.dynamics(), m.drive_gains
    task = load_trajectory(ROOT / "trajectories" / "validation.json")
    period = float(task.period)
    base = SimulationSettings.from_config(config.simulation)
    st = DetectionSettings.from_config(config).replace(false_alarm_rate=rate, block=period)
    rng = np.random.default_rng(seed)
    cal = simulate(
        task.evaluate, calib_periods * period, base.replace(seed=int(rng.integers(1, 2**31)))
    )
    doc = build_thresholds(dyn, gains, [("cal", cal)], [parse_spec("momentum")], st)
    th = parse_thresholds(json.loads(json.dumps(doc)))
    fa = doc["detectors"]["momentum"]["false_alarm"]
    rows = []
    for name, (over, mass) in FALSE_ALARM_CONDITIONS.items():
        events, hours = 0, 0.0
        for _ in range(max(1, unseen_periods // run_periods)):
            s = base.replace(seed=int(rng.integers(1, 2**31)), **over)
            log = simulate(task.evaluate, run_periods * period, s, payload_mass=mass)
            rep, _ = detect_log(dyn, gains, log, th, st, require_covered=False)
            events += len(rep.combined)
            hours += (float(log.t[-1] - log.t[0]) - st.warmup) / 3600.0
        measured = events / hours
        rows.append({"condition": name, "events": events, "hours": hours,
                     "measured_per_hour": measured})  # fmt: skip
        print(f"{name}: {events} events in {hours:.2f} h", flush=True)
    target = out / "false-alarm-conditions.json"
    write_json(target, {"schema": "ursafe-false-alarm-conditions/1", "rate": rate,
                        "stated_per_hour": parse_rate(rate),
                        "expected_per_hour": fa.get("expected_per_hour"),
                        "ci90_per_hour": fa.get("ci90_per_hour"), "rows": rows})  # fmt: skip
    return target
