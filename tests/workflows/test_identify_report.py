"""The identify report (report.md): its notes are computed from the run's values."""

from __future__ import annotations

import json
import re
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from ursafe.workflows.identify_report import cond_note, gain_note, identify_report
from ursafe.workflows.paper import PAPER_COND, PAPER_GAINS

ROOT = Path(__file__).resolve().parents[2]


def _report(
    gains: list[float],
    sources: list[str],
    robot_type: str = "ur10e",
    truth: bool = False,
    truth_in_rms: bool = True,
    cond: float = 400.0,
) -> str:
    n = 6
    floor = [0.04, 0.026, 0.0144, 0.0075, 0.0061, 0.0055]
    rms_a: dict[str, list[float]] = {
        m: [f * (1.0 + 0.01 * k) for f in floor] for k, m in enumerate(("ols", "wls", "pc"), 1)
    }
    if truth and truth_in_rms:
        rms_a["truth"] = floor
    res = SimpleNamespace(
        gains=gains,
        rms={m: [0.1] * n for m in ("ols", "wls", "pc")},
        rms_current=rms_a,
        truth={"validation_rms_current": floor, "drive_gains": PAPER_GAINS, "pi_b": [1.0, 2.0]}
        if truth
        else {},
        timings={"identify": 1.0},
    )
    pc = SimpleNamespace(
        cond=cond, extra={}, pi=np.ones(14 * n), pi_b=[1.1, 2.0], robot_type=robot_type
    )
    dg = SimpleNamespace(
        gains=np.asarray(gains),
        std=np.full(n, 0.1),
        source=sources,
        methods={"ols": gains, "tls": gains},
        signal_ratio=np.full(n, 5.0),
        method="oe",
        warnings=[],
    )
    base = SimpleNamespace(n_base=58, n_base_rigid=40, names=["a", "b"])
    models: dict[str, Any] = {"pc": pc}
    return identify_report(res, models, dg, base, "simulate" if truth else "logs")  # type: ignore[arg-type]


def _current_table(text: str) -> list[list[str]]:
    sec = text.split("## Validation RMS of current prediction (A)")[1].split("\n## ")[0]
    return [
        [c.strip() for c in ln.strip("|").split("|")]
        for ln in sec.splitlines()
        if ln.startswith("|")
    ]


@pytest.mark.parametrize("truth_in_rms", [True, False])
def test_the_simulated_report_has_one_truth_column(truth_in_rms: bool) -> None:
    """The true model's current RMS is one column (whether the run's RMS table has it or
    only the truth does), and the ratio is the pc model's over it."""
    text = _report(list(PAPER_GAINS), ["data"] * 6, truth=True, truth_in_rms=truth_in_rms)
    rows = _current_table(text)
    header = rows[0]
    assert header == ["joint", "ols", "wls", "pc", "truth", "ratio (main)"]
    assert all(len(r) == len(header) for r in rows)
    for r in rows[2:]:
        assert r[5] == "1.030"  # pc = 1.03 x the truth's RMS on every joint
    # a report of recorded logs has no truth and no ratio column
    assert _current_table(_report(list(PAPER_GAINS), ["data"] * 6))[0] == [
        "joint", "ols", "wls", "pc"
    ]  # fmt: skip


def test_the_report_compares_the_drive_gains_with_the_paper() -> None:
    """The note gives K / K_paper per joint and the range in percent, from the values:
    other gains, other numbers; none for another robot than the paper's."""
    factors = [1.147, 1.141, 1.165, 1.239, 1.172, 1.206]
    gains = [g * f for g, f in zip(PAPER_GAINS, factors, strict=True)]
    sources = ["prior", "data", "data", "data", "data", "prior"]
    text = _report(gains, sources)
    (note,) = [ln for ln in text.splitlines() if ln.startswith("**Against the paper's drive")]
    assert "K / K_paper = 1.147, 1.141, 1.165, 1.239, 1.172, 1.206" in note
    assert "+14 % to +24 % against the paper's" in note
    assert "on the joints the data determine, 2, 3, 4, 5; from the prior: 1, 6" in note
    assert "every N·m figure" in note and "contact forces in N" in note
    assert note in gain_note(gains, sources, "ur10e")
    half = [g * 1.005 for g in PAPER_GAINS]
    other = gain_note(half, ["data"] * 6, "ur10e")[1]
    assert "K / K_paper = 1.005, 1.005" in other and "+0.5 % against the paper's" in other
    assert gain_note(gains, sources, "ur5e") == []
    assert "Against the paper's drive gains" not in _report(gains, sources, robot_type="ur5e")


def test_the_report_explains_its_condition_number() -> None:
    for cond in (412.18, 120.0):
        text = _report(list(PAPER_GAINS), ["data"] * 6, cond=cond)
        line = next(ln for ln in text.splitlines() if ln.startswith("cond(W_b)"))
        assert line == cond_note(cond)
        assert f"{cond:.2f}, {cond / PAPER_COND:.2f} times the {PAPER_COND:.2f}" in line
        assert "Not the same quantity" in line and "ursafe trajectory show" in line


@pytest.mark.parametrize("folder", ["results", "results-real"])
def test_the_committed_identify_reports_carry_the_notes(folder: str) -> None:
    """docs/results*/identify/report.md say what the code says of their own artefacts."""
    from ursafe.estimation.model_file import load_model

    d = ROOT / "docs" / folder / "identify"
    if not (d / "report.md").is_file():
        pytest.skip(f"{d} not found")
    text = (d / "report.md").read_text()
    model = load_model(d / "model.json")
    g = json.loads((d / "gains.json").read_text())
    assert cond_note(model.cond) in text
    assert gain_note(g["drive_gains"], g["drive_gains_source"], model.robot_type)[1] in text
    header = next(r for r in _current_table(text) if r[0] == "joint")
    assert header.count("truth") == (1 if folder == "results" else 0)
    assert re.search(r"\+1\d % to \+2\d %", text) or folder == "results"
