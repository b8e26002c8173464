"""`ursafe reproduce`, shortened, end to end (issue 7)."""

from __future__ import annotations

import copy
import json
import re

import pytest

from ursafe.reproduce import TABLE_DETECTORS, reproduce


def _short(cfg):
    cfg = copy.deepcopy(cfg)
    cfg["reproduce"].update(
        duration=10.0,
        free_runs=[20, 21],
        hard_collision="hard:t=5.0,link=4,force=150,duration=0.03,dir=0,0,-1",
        soft_collision="soft:t=6.0,link=3,force=80,duration=2.0,dir=0,0,1",
    )
    return cfg


@pytest.fixture(scope="module")
def repro(quick_config, tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    return reproduce(_short(quick_config), out, lambda m: None)


def test_every_figure_and_table_is_there(repro) -> None:
    text = repro.report.read_text()
    for k in range(1, 9):
        assert f"Figure {k}" in text
    for k in range(1, 6):
        assert f"Table {k}" in text
    for name in re.findall(r"\]\(([^)]+\.png)\)", text):
        assert (repro.outdir / name).stat().st_size > 1000, name


def test_detection_tables_trace_to_the_artefact(repro) -> None:
    text = repro.report.read_text()
    tables = json.loads((repro.outdir / "detection-tables.json").read_text())
    for kind in ("hard", "soft"):
        assert set(tables[kind]) == set(TABLE_DETECTORS)
        for det, row in tables[kind].items():
            assert row["overall"] is not None, f"{det} missed the {kind} collision"
        overall = [f"{tables[kind][d]['overall']:.3f}" for d in tables[kind]]
        assert "| **overall** | " + " | ".join(overall) + " |" in text
    # after the contact (no early false detection), hard within 50 ms, soft within 300 ms
    for det in ("ndob:beta=30", "ndob:beta=5"):
        assert 0.0 <= tables["hard"][det]["overall"] - 5.0 <= 0.050
        assert 0.0 <= tables["soft"][det]["overall"] - 6.0 <= 0.300


@pytest.mark.slow
def test_reproduce_is_deterministic(quick_config, repro, tmp_path) -> None:
    """Same seeds and inputs: the same report, except the measured computation times."""
    again = reproduce(_short(quick_config), tmp_path, lambda m: None)

    def stable(p):
        lines = p.read_text().splitlines()
        a = next(i for i, s in enumerate(lines) if s.startswith("### Table 3"))
        b = next(i for i, s in enumerate(lines) if i > a and s.startswith("### Figure 3"))
        return [s for s in lines[:a] + lines[b:] if not s.startswith("Timings (s)")]

    assert stable(again.report) == stable(repro.report)
    for name in ("detection-tables.json", "thresholds.json"):
        assert (again.outdir / name).read_bytes() == (repro.outdir / name).read_bytes()


@pytest.mark.real
def test_reproduce_real_end_to_end(real_data, tmp_path, monkeypatch) -> None:
    """`make reproduce-real` on the paper's logs: every section, tables computed."""
    from ursafe.config import CONFIG_DIR, load_config
    from ursafe.reproduce import reproduce_real

    monkeypatch.setenv("URSAFE_DATA", str(real_data))
    res = reproduce_real(load_config(CONFIG_DIR / "ur10e-real.toml"), tmp_path, lambda m: None)
    text = res.report.read_text()
    for head in ("Table 1", "Table 2", "Table 3", "Table 4", "Table 5", "nonlinear friction"):
        assert head in text
    # the nonlinear friction narrows the momentum observer's band on the wrist joints
    lines = text.splitlines()
    start = next(i for i, r in enumerate(lines) if r.startswith("| band width, joint"))
    row6 = next(r for r in lines[start:] if r.startswith("| 6 |"))
    lin, nl = (float(x) for x in row6.split("|")[2:5:2])  # momentum linear / nonlinear
    assert 0 < nl < lin
    tables = json.loads((tmp_path / "detection-tables.json").read_text())
    assert tables["hard"]["momentum"]["overall"] is not None
