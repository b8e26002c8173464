"""Monte Carlo campaign (`ursafe evaluate`): 200 simulated collisions, end to end.

Target: 200 collisions in under 10 minutes on this 2-core machine. The
campaign uses the default config ([evaluate]: 3 trajectories, 3 collision-free runs
each for the thresholds and 1 for false positives, several collisions per run in
6 s slots, 9 detector configurations). The identified model comes from a default
`ursafe identify` first (timed separately, not part of the campaign). Baseline of
the campaign row: the 600 s target (ratio < 1 = within target). The rows also say
where the time goes (simulation vs detection) and the simulated time per wall second.
With ``URSAFE_CAMPAIGN_OUT=DIR`` the campaign's outputs (summary.json, report.md,
plots) are kept in DIR (docs/detection-extensions.md quotes them).
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from ursafe.config import load_config
from ursafe.detection.campaign_plan import CampaignSettings
from ursafe.settings import Settings
from ursafe.workflows.evaluate import run_campaign
from ursafe.workflows.evaluate_report import write_campaign
from ursafe.workflows.identify import run_identify

N_COLLISIONS = 200


def run() -> list[dict]:
    cfg = load_config()
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as d:
        out = Path(d)
        t0 = time.perf_counter()
        ident = run_identify(cfg, out / "identify", lambda m: None)
        t_ident = time.perf_counter() - t0
        settings = CampaignSettings.from_config(
            Settings.from_config(cfg).evaluate, collisions=N_COLLISIONS
        )
        t0 = time.perf_counter()
        res = run_campaign(
            ident.model_path,
            settings,
            cfg,
            outdir=out / "evaluate",
            progress=lambda m: print(m, file=sys.stderr),
        )
        write_campaign(res, out / "evaluate")
        wall = time.perf_counter() - t0
        keep = os.environ.get("URSAFE_CAMPAIGN_OUT")
        if keep:
            shutil.copytree(out / "evaluate", keep, dirs_exist_ok=True)
    simulated = sum(r["duration"] for r in res.runs)
    n_runs = len(res.runs)
    best = min(
        (r for r in res.table() if r["hard_delay_median_ms"] is not None),
        key=lambda r: r["hard_delay_median_ms"],
    )
    rows.append(
        {
            "name": f"`ursafe evaluate`: {N_COLLISIONS} collisions, {n_runs} simulated runs "
            f"({simulated:.0f} s of motion), {len(res.labels)} detector configurations",
            "value": round(wall, 2),
            "unit": "s",
            "baseline": 600.0,
            "baseline_unit": "s (target)",
            "ratio": round(wall / 600.0, 3),
            "note": f"simulate {res.timings['simulate']:.0f} s, detect "
            f"{res.timings['detect']:.0f} s, thresholds {res.timings['thresholds']:.1f} s; "
            f"fastest median hard delay: {best['detector']} {best['hard_delay_median_ms']:.0f} ms",
        }
    )
    rows.append(
        {
            "name": "campaign wall time per collision",
            "value": round(wall / N_COLLISIONS, 3),
            "unit": "s",
            "note": f"{simulated / wall:.1f} s of simulated motion per wall-clock second",
        }
    )
    rows.append(
        {
            "name": "identification before the campaign (default `ursafe identify`)",
            "value": round(t_ident, 2),
            "unit": "s",
            "note": "not part of the campaign row (`ursafe evaluate --model` skips it)",
        }
    )
    return rows


if __name__ == "__main__":  # pragma: no cover
    for row in run():
        print(row)
