"""Stated against measured false-alarm rates on the simulated UR10e (not part of run_all).

Calibrates the default detectors ([detection] observers) for 1/10min, 1/h and 1/10h
on one collision-free run of 30 task periods (validation.json), then counts events on
unseen collision-free runs long enough for 20 expected alarms at 1/h (about 20 h of
simulated time, one plant integration shared by all runs), and replays the [run]
collisions with the calibrated bounds and with the paper's margin rule.

Usage: python benchmarks/false_alarm_check.py OUTDIR [MODEL.json [PHASES [CALIB_PERIODS]]]
(without MODEL.json a default `ursafe identify` runs into OUTDIR/identify first).
Writes OUTDIR/false_alarm_check.json and OUTDIR/false_alarm_check.md.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ursafe.config import load_config
from ursafe.detection.thresholds.false_alarm_check import check_false_alarm_rates
from ursafe.io import write_json, write_text


def main(argv: list[str]) -> int:
    out = Path(argv[1])
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_config()
    if len(argv) > 2:
        model = Path(argv[2])
    else:
        from ursafe.workflows.identify import run_identify

        model = run_identify(cfg, out / "identify", lambda m: None).model_path
    phases = int(argv[3]) if len(argv) > 3 else 1
    calib = int(argv[4]) if len(argv) > 4 else 30
    res = check_false_alarm_rates(
        model,
        config=cfg,
        phases=phases,
        calib_periods=calib,
        progress=lambda m: print(m, file=sys.stderr, flush=True),
    )
    write_json(out / "false_alarm_check.json", res.to_dict())
    write_text(out / "false_alarm_check.md", res.markdown())
    print(res.markdown())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
