"""Leave-one-run-out cross-validation against a reference model (the published one).

The bookkeeping on a simulated UR10e with known truth (folds, samples, ratios), the
published model's files and its prediction on a real log, the report and the CLI;
the real four-run cross-validation is slow and reports, not asserts, the 0.8 target.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from tests.conftest import random_trajectory
from ursafe.errors import InputError
from ursafe.settings import Settings
from ursafe.settings.pipeline import EstimationSection, ProcessingSection
from ursafe.validation.crossval import CrossValSettings, leave_one_run_out, process_logs
from ursafe.validation.published import SIZES, read_parameters

FIXED = {"friction_transition": "fixed", "friction_eps": 0.0}


# --------------------------------------------------------------------------- simulated truth
@pytest.fixture(scope="module")
def sim():
    """Three short simulated identification runs and a validation run, and the truth."""
    from ursafe.experiment.simulate import SimulationSettings, simulate
    from ursafe.model import load_robot
    from ursafe.workflows.identify_experiment import truth_model

    robot = load_robot()
    s = SimulationSettings()
    runs = {}
    for k in range(3):
        tr = random_trajectory(20 + k, period=5.0, harmonics=4, scale=0.25)
        runs[f"run{k + 1}"] = simulate(tr.evaluate, tr.period, s.replace(seed=40 + k), robot=robot)
    tr = random_trajectory(30, period=5.0, harmonics=3, scale=0.2)
    val = {"val": simulate(tr.evaluate, tr.period, s.replace(seed=50), robot=robot)}
    cs = CrossValSettings(
        estimation=EstimationSection.from_mapping(
            {**FIXED, "friction_eps": s.friction_eps, "mass_bounds": 0.0}
        ),
        processing=ProcessingSection.from_mapping({"trim_start": 0.5, "trim_end": 0.5}),
    )
    return robot, runs, val, s, truth_model(robot, s), cs


def _recording_fit(model, seen):
    def fit(robot, base, sigs, gains, settings, names):
        seen.append((list(names), [int(x.t.size) for x in sigs]))
        return {"truth": model}

    return fit


def test_folds_are_disjoint_and_cover_every_run(sim) -> None:
    robot, runs, val, s, truth, cs = sim
    seen: list = []
    cv = leave_one_run_out(
        robot, runs, val, s.drive_gains, (robot, truth), cs, _recording_fit(truth, seen)
    )
    assert [f.held_out for f in cv.folds] == list(runs)  # each run held out exactly once
    sizes = {k: v.t.size for k, v in process_logs(runs, cs).items()}
    for f, (names, n_samples) in zip(cv.folds, seen, strict=True):
        assert f.held_out not in f.train and set(f.train) | {f.held_out} == set(runs)
        assert names == f.train and n_samples == [sizes[n] for n in f.train]
        kinds = [e.kind for e in f.evaluations]
        assert kinds == ["held-out", "validation"]
        assert f.evaluations[0].run == f.held_out and f.evaluations[1].run == "val"


def test_the_true_model_against_itself_is_one(sim) -> None:
    """Evaluated on identical samples, the truth over the truth is 1 on every joint, and
    every joint over the target says why: the two errors are the same signal."""
    robot, runs, val, s, truth, cs = sim
    cv = leave_one_run_out(
        robot, runs, val, s.drive_gains, (robot, truth), cs, _recording_fit(truth, [])
    )
    sizes = {k: v.t.size for k, v in process_logs({**runs, **val}, cs).items()}
    for _, e in cv.evaluations():
        assert e.samples == sizes[e.run]
        np.testing.assert_allclose(e.ratio["truth"], 1.0, rtol=1e-12)
        assert e.rms["truth"] == e.rms["published"]
        assert sorted(e.reasons["truth"]) == [1, 2, 3, 4, 5, 6]
        assert all("same error (correlation 1.00)" in r for r in e.reasons["truth"].values())
    for kind in ("held-out", "validation"):
        np.testing.assert_allclose(cv.pooled_ratio[kind]["truth"], 1.0, rtol=1e-12)
    assert not cv.met("truth") and cv.worst("truth")[0] == pytest.approx(1.0)
    doc = json.loads(json.dumps(cv.to_dict()))
    assert doc["met"] == {"truth": False} and len(doc["folds"]) == 3


def test_target_met_when_better_than_the_reference(sim) -> None:
    """A reference with doubled friction is worse; the truth then beats it, no reasons."""
    from dataclasses import replace

    robot, runs, val, s, truth, cs = sim
    pi = truth.pi.copy()
    pi.reshape(6, 14)[:, 11:13] *= 3.0
    worse = replace(truth, pi=pi, extra={})
    cv = leave_one_run_out(
        robot, runs, val, s.drive_gains, (robot, worse), cs, _recording_fit(truth, [])
    )
    for _, e in cv.evaluations():
        assert np.all(np.asarray(e.ratio["truth"]) < 1.0)
    assert cv.worst("truth")[0] < 1.0


@pytest.mark.slow
def test_the_identification_fit_is_near_the_truth(sim) -> None:
    """The default fit (pc, the identification's own estimate) on two runs, scored on the
    third: near the simulator's truth, and the held-out run is never in its fit."""
    robot, runs, val, s, truth, cs = sim
    cv = leave_one_run_out(robot, runs, val, s.drive_gains, (robot, truth), cs)
    assert cv.models == ["pc"] and cv.reference == "published"
    for _, e in cv.evaluations():
        r = np.asarray(e.ratio["pc"])
        assert np.all(np.isfinite(r)) and np.all(r > 0.5) and np.all(r < 1.5), (e.run, r)
        assert set(e.reasons["pc"]) == {j + 1 for j in range(6) if r[j] > cs.target}


def test_bad_inputs_are_refused(sim) -> None:
    robot, runs, val, s, truth, cs = sim
    one = {"run1": runs["run1"]}
    with pytest.raises(InputError, match="at least 2"):
        leave_one_run_out(robot, one, val, s.drive_gains, (robot, truth), cs)
    with pytest.raises(InputError, match="both an identification and a validation"):
        leave_one_run_out(robot, runs, {"run1": runs["run1"]}, s.drive_gains, (robot, truth), cs)
    with pytest.raises(InputError, match="drive gains"):
        leave_one_run_out(robot, runs, val, [1.0] * 5, (robot, truth), cs)


def test_report_and_figure(sim, tmp_path) -> None:
    from ursafe.validation.crossval.plot import plot_crossval
    from ursafe.validation.crossval.report import render

    robot, runs, val, s, truth, cs = sim
    cv = leave_one_run_out(
        robot, runs, val, s.drive_gains, (robot, truth), cs, _recording_fit(truth, [])
    )
    md = render(cv, {"rows": {"run1": [1, 100]}}, "crossval.png")
    assert md.count("\n| run") == 3 + 3  # held out and validation row of each fold
    assert "**not reached**" in md and "`run1` 1–100" in md and "![ratios](crossval.png)" in md
    assert md.count("same error") == 6 * 6
    plot_crossval(cv, tmp_path / "cv.png")
    assert (tmp_path / "cv.png").stat().st_size > 10_000


# --------------------------------------------------------------------------- the published model
def _write_parameters(path, **override) -> None:
    vals = {name: " ".join(["1.5"] * size) for name, size in SIZES.items()}
    vals.update(override)
    path.write_text("comment line\n\n" + "\n".join(f"{k} = [{v}]" for k, v in vals.items()))


def test_published_parameter_file_is_read_and_checked(tmp_path) -> None:
    p = tmp_path / "par.txt"
    _write_parameters(p)
    par = read_parameters(p)
    assert par.pi().shape == (84,) and par.drive_gains.tolist() == [1.5] * 6
    with pytest.raises(InputError, match="not found"):
        read_parameters(tmp_path / "none.txt")
    _write_parameters(p, pi_frcn="1 2 3")
    with pytest.raises(InputError, match="pi_frcn has 3 numbers, expected 18"):
        read_parameters(p)
    _write_parameters(p, drvGains="1 2 x 4 5 6")
    with pytest.raises(InputError, match="drvGains holds a value that is not a number"):
        read_parameters(p)
    p.write_text("pi_rgd = [1]\n")
    with pytest.raises(InputError, match="pi_rgd has 1 numbers"):
        read_parameters(p)


def test_published_folder_without_urdf_is_refused(tmp_path) -> None:
    from ursafe.validation.published import PARAMETERS_FILE, load_published

    _write_parameters(tmp_path / PARAMETERS_FILE)
    with pytest.raises(InputError, match="URDF not found"):
        load_published(tmp_path)
    with pytest.raises(InputError, match="reference folder"):
        load_published(tmp_path / "nope")


@pytest.mark.real
def test_published_model_explains_the_real_current(real_data, reference_dir) -> None:
    """On the validation run (the authors' rows) the published model explains most of the
    variance of every joint's current, with the authors' own gains."""
    from ursafe.config import CONFIG_DIR, load_config
    from ursafe.experiment.importers import load_any_log
    from ursafe.experiment.rows import row_window
    from ursafe.validation.published import load_published

    pm = load_published(reference_dir)
    assert pm.model.drive_gains.tolist() == pytest.approx(
        [10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232]
    )
    cfg = load_config(CONFIG_DIR / "ur10e-real.toml")
    path = real_data / "validation" / "ur-20_01_17-ptp_10_points.csv"
    log = row_window(load_any_log(path)[0], path, [700, 4200], "rows")
    (sig,) = process_logs(
        {"val": log}, CrossValSettings.from_config(Settings.from_config(cfg))
    ).values()
    v = pm.validate(sig)
    explained = 1.0 - v.rms_current**2 / np.var(sig.current, axis=0)
    assert np.all(explained > 0.5), explained
    assert np.all(v.rms_current < np.std(sig.current, axis=0))


def test_cli_without_reference_is_one_line_exit_4(tmp_path) -> None:
    from ursafe.cli.main import main

    cfg = tmp_path / "c.toml"
    cfg.write_text('[identify]\nsource = "logs"\n')
    (tmp_path / "data").mkdir()
    r = CliRunner().invoke(
        main,
        ["crossval", "-c", str(cfg), "--data", str(tmp_path / "data"), "--reference",
         str(tmp_path / "ref"), "-o", str(tmp_path / "out")],
    )  # fmt: skip
    assert r.exit_code == 4, r.output
    assert r.stderr.count("\n") == 1 and "reference folder" in r.stderr
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- the real runs
@pytest.mark.slow
@pytest.mark.real
def test_real_leave_one_run_out(real_data, reference_dir, tmp_path) -> None:
    """The four identification runs of the paper's data, through the CLI: the structure of
    the result; the 0.8 target is reported (printed), asserted only where it is met."""
    from ursafe.cli.main import main
    from ursafe.config import CONFIG_DIR

    out = tmp_path / "cv"
    r = CliRunner().invoke(
        main,
        ["crossval", "-c", str(CONFIG_DIR / "ur10e-real.toml"), "--data", str(real_data),
         "--reference", str(reference_dir), "-o", str(out), "--json"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert len(doc["runs"]) == 4 and doc["models"] == ["pc", "pc+nl-friction"]
    for fold in doc["folds"]:
        assert fold["held_out"] not in fold["train"] and len(fold["train"]) == 3
        assert [e["kind"] for e in fold["evaluations"]] == ["held-out", "validation"]
        for e in fold["evaluations"]:
            for m in doc["models"]:
                ratio = np.asarray(e["ratio"][m])
                assert np.all(np.isfinite(ratio)) and np.all(ratio > 0)
                over = {int(j) for j in e["reasons"][m]}
                assert over == {j + 1 for j in range(6) if ratio[j] > doc["target"]}
    assert (out / "report.md").is_file() and (out / "crossval.png").is_file()
    for m in doc["models"]:
        w = doc["worst"][m]
        print(f"{m}: target {doc['target']} met: {doc['met'][m]}; worst {w['ratio']:.2f}"
              f" (joint {w['joint']}, {w['run']}, fold {w['fold']})")  # fmt: skip
