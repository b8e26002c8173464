"""Fail-safe: never a plausible answer from an input the tool did not really evaluate.

Each bad input gives a non-zero exit code of the documented table (ursafe.errors),
one ``error:`` line naming the file and the problem, no traceback, its inputs
unchanged and no output left behind. Property-based cases (hypothesis) corrupt the
log, model, thresholds and config readers at random.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ursafe.cli.main import main
from ursafe.errors import (
    EXIT_BAD_INPUT,
    EXIT_COLLISION,
    EXIT_NOT_EVALUATED,
    EXIT_OK,
    EXIT_USAGE,
    most_severe,
)
from ursafe.settings import Settings

ROOT = Path(__file__).resolve().parents[2]


def run(*args: str):
    return CliRunner().invoke(main, [str(a) for a in args])


def digest(paths) -> dict[str, str]:
    return {str(p): hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in paths}


def assert_refused(r, code: int, *fragments: str) -> str:
    """Exit ``code``, exactly one ``error:`` line holding ``fragments``, no traceback."""
    text = r.output
    assert r.exit_code == code, (r.exit_code, text)
    assert "Traceback" not in text
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    errors = [ln for ln in text.splitlines() if ln.startswith("error:")]
    if code == EXIT_USAGE:  # click's own usage message
        assert "Error:" in text or errors, text
        return text
    assert len(errors) == 1, text
    for f in fragments:
        assert f in errors[0], (f, errors[0])
    return errors[0]


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """A truth model.json, a collision-free log, a collision log and thresholds (8 s runs)."""
    from ursafe.config import load_config
    from ursafe.experiment.collisions import parse_collision
    from ursafe.experiment.log import write_log
    from ursafe.experiment.simulate import (
        SimulationSettings,
        simulate,
        simulate_seeds,
        truth_params,
    )
    from ursafe.io import write_json
    from ursafe.model import load_robot
    from ursafe.trajectory import load_trajectory

    out = tmp_path_factory.mktemp("failsafe")
    robot = load_robot()
    s = SimulationSettings.from_config(Settings.from_config(load_config()).simulation)
    traj = load_trajectory(ROOT / "trajectories" / "validation.json")
    # two noise seeds of one collision-free motion: one integration of the plant
    # (simulate_seeds: each log identical to its own simulate call)
    free, check = simulate_seeds(traj.evaluate, 8.0, s, [31, 32], robot=robot)
    coll = simulate(
        traj.evaluate,
        8.0,
        s.replace(seed=33),
        collisions=[parse_collision("hard:link=3,t=4,force=300")],
        robot=robot,
    )
    paths = {"free": out / "free.h5", "check": out / "check.h5", "coll": out / "coll.h5"}
    write_log(paths["free"], free)
    write_log(paths["check"], check)
    write_log(paths["coll"], coll)
    model = out / "model.json"
    write_json(
        model,
        {
            "schema": "ursafe-model/1",
            "robot": "ur10e",
            "method": "truth",
            "pi": truth_params(robot, s),
            "drive_gains": list(s.drive_gains),
            "friction_eps": s.friction_eps,
            "urdf": None,
        },
    )
    th = out / "th.json"
    r = run("thresholds", model, paths["free"], "--observer", "momentum", "-o", th)
    assert r.exit_code == 0, r.output
    return {"dir": out, "model": model, "th": th, **paths, "logs": (free, check, coll)}


def _copy_log(env, name: str, dst: Path, edit) -> Path:
    shutil.copy(env[name], dst)
    with h5py.File(dst, "r+") as f:
        edit(f)
    return dst


# --------------------------------------------------------------------------- exit codes


def test_exit_code_table_order():
    assert most_severe([]) == EXIT_OK
    assert most_severe([0, 1, 0]) == EXIT_COLLISION
    assert most_severe([1, 3]) == EXIT_NOT_EVALUATED
    assert most_severe([3, 4, 1]) == EXIT_BAD_INPUT
    assert most_severe([4, 5]) == 5


def test_detect_good_logs_unchanged_and_covered(env):
    r = run("detect", env["model"], env["coll"], "--thresholds", env["th"], "--json")
    assert r.exit_code == EXIT_COLLISION, r.output
    rep = json.loads(r.stdout)
    assert rep["events"] and rep["ground_truth"]["combined"]["missed"] == 0
    cov = rep["coverage"]
    assert cov["n_samples"] == rep["n_samples"] and cov["window_fraction"] > 0.99
    assert cov["fraction"] == pytest.approx(7 / 8, abs=1e-3)  # of the whole log: 1 s warm-up
    assert cov["n_evaluated"] < cov["n_samples"]  # the warm-up is not evaluated
    assert cov["per_detector"]["momentum"] == cov["n_evaluated"]
    r = run("detect", env["model"], env["check"], "--thresholds", env["th"], "--json")
    assert r.exit_code in (EXIT_OK, EXIT_COLLISION)
    rep = json.loads(r.stdout)
    assert r.exit_code == (EXIT_COLLISION if rep["events"] else EXIT_OK)


def test_log_shorter_than_warmup_is_not_evaluated(env, tmp_path):
    from ursafe.experiment.log import read_log, write_log

    log = read_log(env["coll"])
    k = int(np.searchsorted(log.t, log.t[0] + 0.5))
    short = tmp_path / "short.h5"
    write_log(short, log.slice(0, k) if hasattr(log, "slice") else _head(log, k))
    r = run("detect", env["model"], short, "--thresholds", env["th"])
    assert_refused(r, EXIT_NOT_EVALUATED, "short.h5", "nothing was evaluated")


def _head(log, k):
    import dataclasses

    fields = {}
    for f in dataclasses.fields(log):
        v = getattr(log, f.name)
        if isinstance(v, np.ndarray) and v.shape[:1] == log.t.shape:
            v = v[:k]
        elif f.name == "extras":
            v = {n: a[:k] for n, a in v.items()}
        fields[f.name] = v
    return dataclasses.replace(log, **fields)


def test_warmup_past_the_end_is_not_evaluated(env, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[detection]\nwarmup = 1e9\n")
    r = run("detect", env["model"], env["coll"], "--thresholds", env["th"], "-c", cfg)
    assert_refused(r, EXIT_NOT_EVALUATED, "coll.h5", "nothing was evaluated")


def test_gaps_are_warnings_and_too_little_coverage_is_an_error(env, tmp_path):
    from ursafe.experiment.log import read_log, write_log

    log = read_log(env["check"])
    n = log.t.size
    # drop a block of 0.3 s in the middle: one gap, still > 90 % covered
    keep = np.ones(n, dtype=bool)
    keep[n // 2 : n // 2 + 150] = False
    gap = tmp_path / "gap.h5"
    write_log(gap, _take(log, keep))
    r = run("detect", env["model"], gap, "--thresholds", env["th"], "--json")
    assert r.exit_code in (EXIT_OK, EXIT_COLLISION), r.output
    rep = json.loads(r.stdout)
    assert len(rep["coverage"]["gaps"]) == 1
    assert any("time gap" in w for w in rep["warnings"])
    # keep only every 10th sample of the second half: less than 90 % covered
    keep = np.ones(n, dtype=bool)
    keep[n // 3 :] = np.arange(n - n // 3) % 10 == 0
    holes = tmp_path / "holes.h5"
    write_log(holes, _take(log, keep))
    r = run("detect", env["model"], holes, "--thresholds", env["th"])
    assert_refused(r, EXIT_NOT_EVALUATED, "holes.h5", "could be evaluated", "time gap")


def _take(log, keep):
    import dataclasses

    fields = {}
    n = log.t.size
    for f in dataclasses.fields(log):
        v = getattr(log, f.name)
        if isinstance(v, np.ndarray) and v.shape[:1] == (n,):
            v = v[keep]
        elif f.name == "extras":
            v = {k: a[keep] for k, a in v.items()}
        fields[f.name] = v
    return dataclasses.replace(log, **fields)


# --------------------------------------------------------------------------- plausibility


@pytest.mark.parametrize("command", ["thresholds", "detect", "process"])
def test_hdf5_spike_is_refused_by_every_reader(env, tmp_path, command):
    def spike(f):
        cur = f["current"][...]
        cur[1234, 2] = 1e154
        f["current"][...] = cur

    bad = _copy_log(env, "free", tmp_path / "spike.h5", spike)
    before = digest([bad, env["model"], env["th"]])
    out = tmp_path / "out.json"
    args = {
        "thresholds": ("thresholds", env["model"], bad, "-o", out),
        "detect": ("detect", env["model"], bad, "--thresholds", env["th"]),
        "process": ("process", bad, "-o", out),
    }[command]
    r = run(*args)
    assert_refused(r, EXIT_BAD_INPUT, "spike.h5", "'current'", "1e+154", "sample 1234", "joint 3")
    assert digest([bad, env["model"], env["th"]]) == before
    assert not out.exists()


def test_threshold_outlier_is_refused_unless_allowed(env, tmp_path):
    def spike(f):
        cur = f["current"][...]
        cur[2000, 1] = 95.0  # plausible for a current sensor (< 100 A), absurd for this run
        f["current"][...] = cur

    bad = _copy_log(env, "free", tmp_path / "outlier.h5", spike)
    out = tmp_path / "th.json"
    r = run("thresholds", env["model"], bad, "--observer", "momentum", "-o", out)
    assert_refused(r, EXIT_BAD_INPUT, "outlier.h5", "joint 2", "isolated outlier")
    assert not out.exists()
    r = run(
        "thresholds", env["model"], bad, "--observer", "momentum", "-o", out, "--allow-outliers"
    )
    assert r.exit_code == 0 and out.exists(), r.output


def test_absurd_thresholds_file_is_refused(env, tmp_path):
    doc = json.loads(env["th"].read_text())
    doc["detectors"]["momentum"]["upper"] = [1e300] * 6
    bad = tmp_path / "th-absurd.json"
    bad.write_text(json.dumps(doc))
    r = run("detect", env["model"], env["coll"], "--thresholds", bad)
    assert_refused(r, EXIT_BAD_INPUT, "th-absurd.json", "momentum", "beyond")


def test_inconsistent_model_claiming_pc_is_refused(env, tmp_path):
    doc = json.loads(env["model"].read_text())
    doc["method"] = "pc"
    doc["pi"][14 * 2 + 9] = -5.0  # link 3 mass
    bad = tmp_path / "model-neg.json"
    bad.write_text(json.dumps(doc))
    r = run("detect", bad, env["coll"], "--thresholds", env["th"])
    assert_refused(r, EXIT_BAD_INPUT, "model-neg.json", "physically consistent", "link 3")


def test_model_of_another_robot_is_refused(env, tmp_path):
    doc = json.loads(env["model"].read_text())
    doc["robot"] = "ur5e"
    other = tmp_path / "ur5e-model.json"
    other.write_text(json.dumps(doc))
    r = run("detect", other, env["coll"], "--thresholds", env["th"])
    assert_refused(r, EXIT_BAD_INPUT, "coll.h5", "'ur10e'", "'ur5e'")


# --------------------------------------------------------------------------- outputs


@pytest.mark.parametrize(
    "make_args",
    [
        lambda e, link: ("process", e["free"], "-o", e["free"]),
        lambda e, link: ("process", e["free"], "-o", link),
        lambda e, link: ("thresholds", e["model"], e["free"], "-o", e["model"]),
        lambda e, link: ("thresholds", e["model"], e["free"], "-o", e["free"]),
        lambda e, link: ("import", e["free"], "-o", e["free"]),
        lambda e, link: ("estimate", e["free"], "--drive-gains", e["model"], "-o", e["model"]),
        lambda e, link: ("detect", e["model"], e["coll"], "--thresholds", e["th"],
                         "--plot", e["th"]),
    ],
    ids=["process", "process-link", "thresholds-model", "thresholds-log", "import", "estimate",
         "detect-plot"],
)  # fmt: skip
def test_output_equal_to_an_input_is_refused(env, tmp_path, make_args):
    link = tmp_path / "alias.h5"
    os.symlink(env["free"], link)
    files = [env["free"], env["model"], env["th"], env["coll"]]
    before = digest(files)
    r = run(*make_args(env, link))
    assert_refused(r, EXIT_BAD_INPUT, "is the input")
    assert digest(files) == before


def test_staged_output_folder_may_not_hold_an_input(tmp_path):
    cfg = tmp_path / "out" / "my.toml"
    cfg.parent.mkdir()
    cfg.write_text("")
    r = run("identify", "-c", cfg, "-o", tmp_path / "out")
    assert_refused(r, EXIT_BAD_INPUT, "contains the input")
    assert cfg.exists()


def test_interrupted_stage_run_leaves_the_earlier_result(tmp_path, monkeypatch):
    from ursafe.config import load_config
    from ursafe.workflows import identify

    out = tmp_path / "ident"
    out.mkdir()
    (out / "model.json").write_text('{"earlier": true}')
    calls = []

    def progress(msg: str) -> None:
        calls.append(msg)
        if len(calls) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        identify.run_identify(load_config(), out, progress)
    assert sorted(p.name for p in out.iterdir()) == ["model.json"]
    assert json.loads((out / "model.json").read_text()) == {"earlier": True}
    assert [p.name for p in tmp_path.iterdir()] == ["ident"]  # no .partial folder left


def test_files_follow_the_umask(tmp_path):
    from ursafe.io import write_json

    old = os.umask(0o022)
    try:
        write_json(tmp_path / "a.json", {"x": 1})
    finally:
        os.umask(old)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o644


# --------------------------------------------------------------------------- values


def test_bad_values_are_named(env, tmp_path):
    r = run("simulate", ROOT / "trajectories" / "validation.json", "-o", tmp_path / "x.h5",
            "--rate", "0")  # fmt: skip
    assert_refused(r, EXIT_USAGE)
    assert "--rate" in r.output
    r = run("detect", env["model"], env["coll"], "--thresholds", env["th"], "--friction-eps", "nan")
    assert_refused(r, EXIT_USAGE)
    assert "not a finite number" in r.output
    cfg = tmp_path / "obs.toml"
    for text, frag in (
        ("[observers.ndob]\nbogus = 1\n", "unknown key [observers.ndob] bogus"),
        ("[observers.ndob]\nbeta = -5\n", "beta = -5: expected > 0"),
        ("[processing]\norder = 500\n", "order = 500"),
    ):
        cfg.write_text(text)
        r = run("detect", env["model"], env["coll"], "--thresholds", env["th"], "-c", cfg)
        assert_refused(r, EXIT_BAD_INPUT, "obs.toml", frag)
    traj = json.loads((ROOT / "trajectories" / "validation.json").read_text())
    traj["period"] = 1e9
    traj.pop("wf", None)
    tj = tmp_path / "long.json"
    tj.write_text(json.dumps(traj))
    r = run("simulate", tj, "-o", tmp_path / "y.h5")
    assert_refused(r, EXIT_BAD_INPUT, "long.json", "period")
    assert not (tmp_path / "y.h5").exists()


def test_process_one_sample(env, tmp_path):
    from ursafe.experiment.log import read_log, write_log

    one = tmp_path / "one.h5"
    write_log(one, _head(read_log(env["free"]), 1))
    r = run("process", one, "-o", tmp_path / "p.h5")
    assert_refused(r, EXIT_BAD_INPUT, "one.h5", "1 sample")


# --------------------------------------------------------------------------- trajectories


def test_export_refuses_a_trajectory_beyond_the_robot(tmp_path):
    doc = json.loads((ROOT / "trajectories" / "validation.json").read_text())
    doc["a"] = (18 * np.asarray(doc["a"])).tolist()
    doc["b"] = (18 * np.asarray(doc["b"])).tolist()
    for k in ("c_pol", "cond", "limits_report"):
        doc.pop(k, None)
    fast = tmp_path / "fast.json"
    fast.write_text(json.dumps(doc))
    out = tmp_path / "fast.script"
    r = run("trajectory", "export", fast, "--urscript", "-o", out)
    assert_refused(r, EXIT_BAD_INPUT, "fast.json", "robot's own limits", "no program")
    assert not out.exists()


def test_export_of_a_feasible_trajectory_still_works(tmp_path):
    out = tmp_path / "ok.script"
    r = run("trajectory", "export", ROOT / "trajectories" / "default.json", "--urscript", "-o", out)
    assert r.exit_code == 0, r.output
    assert out.exists() and "speedj" in out.read_text()


# --------------------------------------------------------------------------- real CSV logs


@pytest.fixture(scope="module")
def real_env(real_data, tmp_path_factory, env):
    return real_data, tmp_path_factory.mktemp("real-failsafe")


def test_truncated_real_csv_is_not_evaluated(real_env, env):
    real, tmp = real_env
    lines = (real / "collision" / "collision_wrist.csv").read_text().splitlines(keepends=True)
    head = tmp / "head90.csv"
    head.write_text("".join(lines[:90]))
    r = run("detect", env["model"], head, "--thresholds", env["th"])
    assert_refused(r, EXIT_NOT_EVALUATED, "head90.csv")
    # a time column that breaks after row 150: the import keeps 150 rows of the file
    broken = tmp / "broken.csv"
    out = []
    for i, ln in enumerate(lines):
        if i > 150 and ln.strip():
            fields = ln.split(",")
            fields[0] = "0.0"
            ln = ",".join(fields)
        out.append(ln)
    broken.write_text("".join(out))
    r = run("detect", env["model"], broken, "--thresholds", env["th"])
    assert_refused(r, EXIT_NOT_EVALUATED, "broken.csv")


# --------------------------------------------------------------------------- fuzz


CORRUPTIONS = st.sampled_from(["nan", "inf", "huge", "shape", "order", "truncate", "dtype"])
DATASETS = st.sampled_from(["t", "q", "qd", "current"])


def _corrupt_log(src: Path, dst: Path, how: str, name: str, index: int) -> None:
    if how == "truncate":
        data = src.read_bytes()
        dst.write_bytes(data[: max(64, (index * 9973) % len(data))])
        return
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        a = f[name][...].astype(float)
        i = index % a.shape[0]
        if how == "nan":
            a.flat[i] = np.nan
        elif how == "inf":
            a.flat[i] = np.inf
        elif how == "huge":
            a.flat[i] = 1e154
        elif how == "order":
            if name != "t":
                a = f["t"][...]
                name = "t"
            a[i], a[i - 1] = a[i - 1], a[i]
            if a[i] == a[i - 1]:
                a[i] = a[i - 1]
        if how in ("shape", "dtype"):
            del f[name]
            if how == "shape":
                f[name] = a[:-3]
            else:
                f[name] = np.array([b"x"] * a.shape[0])
        else:
            f[name][...] = a


@settings(
    max_examples=30,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    how=CORRUPTIONS,
    name=DATASETS,
    index=st.integers(1, 3999),
    cmd=st.sampled_from(["detect", "thresholds", "process"]),
)
def test_fuzz_log_readers(env, tmp_path, how, name, index, cmd):
    bad = tmp_path / f"fuzz-{how}-{name}-{index}.h5"
    _corrupt_log(env["free"], bad, how, name, index)
    out = tmp_path / f"out-{how}-{name}-{index}.json"
    args = {
        "detect": ("detect", env["model"], bad, "--thresholds", env["th"]),
        "thresholds": ("thresholds", env["model"], bad, "--observer", "momentum", "-o", out),
        "process": ("process", bad, "-o", out),
    }[cmd]
    before = digest([bad, env["model"], env["th"]])
    r = run(*args)
    if how == "order" and r.exit_code in (EXIT_OK, EXIT_COLLISION):
        pytest.fail(f"a log with time out of order was accepted: {r.output}")
    assert_refused(r, EXIT_BAD_INPUT, bad.name)
    assert digest([bad, env["model"], env["th"]]) == before
    assert not out.exists()


JSON_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=8),
)


@settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    which=st.sampled_from(["model", "th"]),
    key=st.sampled_from(
        ["pi", "drive_gains", "friction_eps", "schema", "detectors", "urdf", "upper"]
    ),
    value=JSON_VALUES,
)  # fmt: skip
def test_fuzz_model_and_thresholds_readers(env, tmp_path, which, key, value):
    doc = json.loads(env[which].read_text())
    if key == "upper" and which == "th":
        doc["detectors"]["momentum"]["upper"] = value
    elif key in doc or which == "model":
        doc[key] = value
    else:
        doc["detectors"] = value
    bad = tmp_path / f"bad-{which}.json"
    bad.write_text(json.dumps(doc, allow_nan=True))
    model = bad if which == "model" else env["model"]
    th = bad if which == "th" else env["th"]
    before = digest([bad, env["coll"]])
    r = run("detect", model, env["coll"], "--thresholds", th)
    if r.exit_code in (EXIT_OK, EXIT_COLLISION):
        # the mutation kept the file valid (e.g. friction_eps = None, urdf = None): the
        # detection must then be the unmutated one
        ref = run("detect", env["model"], env["coll"], "--thresholds", env["th"])
        assert r.exit_code == ref.exit_code, (key, value, r.output)
    else:
        assert_refused(r, EXIT_BAD_INPUT, bad.name)
    assert digest([bad, env["coll"]]) == before


@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
@given(
    section=st.sampled_from(["detection", "thresholds", "observers.ndob", "processing", "bogus"]),
    key=st.sampled_from(["warmup", "margin", "beta", "order", "min_coverage", "typo"]),
    value=st.one_of(st.just("'x'"), st.just("-1"), st.just("nan"), st.just("1e400"), st.just("[]")),
)
def test_fuzz_config_reader(env, tmp_path, section, key, value):
    cfg = tmp_path / "fuzz.toml"
    cfg.write_text(f"[{section}]\n{key} = {value}\n")
    r = run("detect", env["model"], env["coll"], "--thresholds", env["th"], "-c", cfg)
    # every value offered is wrong where it stands (type, sign, finiteness, unknown key)
    assert_refused(r, EXIT_BAD_INPUT, "fuzz.toml")


def test_model_with_absurd_parameters_is_refused(env, tmp_path):
    doc = json.loads(env["model"].read_text())
    doc["pi"][14 * 1 + 3] = 1e152
    bad = tmp_path / "model-huge.json"
    bad.write_text(json.dumps(doc))
    r = run("detect", bad, env["coll"], "--thresholds", env["th"])
    assert_refused(r, EXIT_BAD_INPUT, "model-huge.json", "link 2", "1e+152")


def test_optimize_with_infeasible_limits_writes_nothing(tmp_path):
    cfg = tmp_path / "tight.toml"
    tiny = "[" + ", ".join(["1e-4"] * 6) + "]"
    cfg.write_text(f"[trajectory]\nqd_max = {tiny}\nqdd_max = {tiny}\n")
    out = tmp_path / "inf.json"
    r = run("trajectory", "optimize", "-N", "2", "-T", "4", "--restarts", "1", "-c", cfg, "-o", out)
    assert_refused(r, EXIT_BAD_INPUT, "no feasible", "nothing was written")
    assert not out.exists()
