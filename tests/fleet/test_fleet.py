"""ursafe fleet / simulate-fleet: manifests, grouping, replay on Dask equal to detect per log."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.cli.main import main
from ursafe.errors import InputError

FLEET_CFG = """
[simulate_fleet]
slot = 2.0
collisions_per_log = 3.0
"""


def _cli(*args: str):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def _simulate(
    out: Path, robots: int, logs: int, seed: int, duration: float = 6.0, free: float = 20.0
) -> Path:
    cfg = out.parent / f"{out.name}.toml"
    cfg.write_text(FLEET_CFG)
    r = _cli(
        "simulate-fleet", str(robots), "-o", str(out), "--logs-per-robot", str(logs),
        "--duration", str(duration), "--free-duration", str(free), "--rate", "100",
        "--seed", str(seed), "-c", str(cfg),
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    return out / "manifest.toml"


def _corrupt(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])  # a truncated HDF5 file


# --------------------------------------------------------------------------- manifest


def test_manifest_toml_and_csv_agree(tmp_path):
    from ursafe.fleet.manifest import read_manifest

    for name in ("a1.h5", "a2.h5", "b.csv"):
        (tmp_path / name).write_text(name)  # three different logs (same content: one log)
    (tmp_path / "m.toml").write_text(
        'schema = "ursafe-fleet/1"\n'
        '[[robot]]\nname = "a"\nmodel = "ma.json"\nthresholds = "ta.json"\nlogs = ["a*.h5"]\n'
        '[[robot]]\nname = "b"\nmodel = "mb.json"\nthresholds = "tb.json"\n'
        'logs = [{ path = "b.csv", start = "2026-01-05T06:00:00" }]\n'
    )
    (tmp_path / "m.csv").write_text(
        "robot,model,thresholds,log,start\n"
        "a,ma.json,ta.json,a*.h5,\n"
        "b,mb.json,tb.json,b.csv,2026-01-05T06:00:00\n"
    )
    mt, mc = read_manifest(tmp_path / "m.toml"), read_manifest(tmp_path / "m.csv")
    for m in (mt, mc):
        assert [r.name for r in m.robots] == ["a", "b"]
        assert [Path(lg.path).name for lg in m.robots[0].logs] == ["a1.h5", "a2.h5"]
        assert m.robots[1].logs[0].start == "2026-01-05T06:00:00+00:00"  # UTC when no offset
        assert Path(m.robots[0].model) == tmp_path / "ma.json"
    assert [(r.model, r.logs) for r in mt.robots] == [(r.model, r.logs) for r in mc.robots]


@pytest.mark.parametrize(
    "body, message",
    [
        ('[[robot]]\nname = "a"\nmodel = "m"\nthresholds = "t"\nlogs = ["none*.h5"]\n',
         "no file matches"),
        ('[[robot]]\nname = "a"\nmodel = "m"\nthresholds = "t"\nlogs = ["x.h5"]\n'
         '[[robot]]\nname = "a"\nmodel = "m"\nthresholds = "t"\nlogs = ["y.h5"]\n',
         "listed twice"),
        ('[[robot]]\nname = "a"\nmodel = "m"\nthresholds = "t"\nlogs = ["x.h5", "x.h5"]\n',
         "listed twice"),
        ('[[robot]]\nname = "a"\nmodel = "m"\nthresholds = "t"\nlogs = []\n', "non-empty"),
        ('[[robot]]\nname = "a"\nmodel = "m"\nlogs = ["x.h5"]\n', "'thresholds'"),
        ('[[robot]]\nname = "a"\nmodel = "m"\nthresholds = "t"\nlogs = ["x.h5"]\nspeed = 1\n',
         "unknown key"),
        ('[[robot]]\nname = "a"\nmodel = "m"\nthresholds = "t"\n'
         'logs = [{ path = "x.h5", start = "monday" }]\n', "ISO 8601"),
        ('schema = "other/2"\n', "unknown manifest schema"),
    ],
)  # fmt: skip
def test_manifest_errors_name_the_file(tmp_path, body, message):
    from ursafe.fleet.manifest import read_manifest

    p = tmp_path / "m.toml"
    p.write_text(body)
    with pytest.raises(InputError, match=message) as err:
        read_manifest(p)
    assert str(p) in str(err.value)


def _two_robots(tmp_path: Path, log_a: str, log_b: str) -> Path:
    p = tmp_path / "m.toml"
    p.write_text(
        f'[[robot]]\nname = "a"\nmodel = "m"\nthresholds = "t"\nlogs = ["{log_a}"]\n'
        f'[[robot]]\nname = "b"\nmodel = "m"\nthresholds = "t"\nlogs = ["{log_b}"]\n'
    )
    return p


@pytest.mark.parametrize("how", ["hard link", "symbolic link", "copy", "same path"])
def test_a_log_listed_twice_under_two_names_is_refused_naming_both(tmp_path, how):
    """One log listed for two robots - through a hard link, a symbolic link, as a copy
    or by one path spelt twice - is refused (exit 4) with both entries named."""
    import os
    import shutil

    from ursafe.fleet.manifest import read_manifest

    (tmp_path / "logs").mkdir()
    src = tmp_path / "logs" / "day1.h5"
    src.write_bytes(b"log-bytes" * 100)
    other = {"hard link": "twin.h5", "symbolic link": "link.h5", "copy": "copy.h5",
             "same path": "../logs/day1.h5"}[how]  # fmt: skip
    target = tmp_path / "logs" / other
    if how == "hard link":
        os.link(src, target)
    elif how == "symbolic link":
        target.symlink_to(src)
    elif how == "copy":
        shutil.copyfile(src, target)
    p = _two_robots(tmp_path, "logs/day1.h5", f"logs/{other}")
    why = {"hard link": "one file under two paths", "symbolic link": "one file under two paths",
           "copy": "the same content", "same path": "the same path"}[how]  # fmt: skip
    with pytest.raises(InputError) as err:
        read_manifest(p)
    msg = str(err.value)
    assert str(p) in msg and "listed twice" in msg and why in msg
    assert f"{tmp_path / 'logs' / 'day1.h5'} (robot a)" in msg
    assert f"{tmp_path / 'logs' / other} (robot b)" in msg
    r = _cli("fleet", str(p), "-o", str(tmp_path / "out"), "--serial")
    assert r.exit_code == 4 and not (tmp_path / "out").exists()
    assert len(r.stderr.strip().splitlines()) == 1 and "(robot b)" in r.stderr


def test_logs_alike_in_size_or_start_are_not_duplicates(tmp_path, monkeypatch):
    """Same size and the same first bytes is not the same log; missing and empty files
    are left to fail on their own."""
    from ursafe.fleet import manifest as mf

    monkeypatch.setattr(mf, "_HEAD_BYTES", 8)  # the whole-file hash beyond the head
    (tmp_path / "a.h5").write_bytes(b"H" * 8 + b"tail-one")
    (tmp_path / "b.h5").write_bytes(b"H" * 8 + b"tail-two")
    (tmp_path / "c.h5").write_bytes(b"H" * 8 + b"tail-one")
    (tmp_path / "e1.h5").write_bytes(b"")
    (tmp_path / "e2.h5").write_bytes(b"")
    m = mf.read_manifest(_two_robots(tmp_path, "a.h5", "b.h5"))
    assert m.n_logs == 2
    assert mf.read_manifest(_two_robots(tmp_path, "e1.h5", "e2.h5")).n_logs == 2
    assert mf.read_manifest(_two_robots(tmp_path, "gone1.h5", "gone2.h5")).n_logs == 2
    with pytest.raises(InputError, match=r"a.h5 \(robot a\) and .*c.h5 \(robot b\) have the same"):
        mf.read_manifest(_two_robots(tmp_path, "a.h5", "c.h5"))


def test_tasks_group_one_robot_each_and_cover_every_log(tmp_path):
    from ursafe.fleet.execute import make_tasks
    from ursafe.fleet.manifest import FleetLog, Manifest, RobotEntry
    from ursafe.fleet.replay import DetectOptions

    robots = [
        RobotEntry(f"r{i}", "m", "t", [FleetLog(f"/l/{i}-{k}.h5") for k in range(n)])
        for i, n in enumerate([7, 1, 4])
    ]
    m = Manifest(tmp_path / "m.toml", robots)
    for size, slots in [(0, 1), (0, 2), (0, 8), (3, 2), (100, 2)]:
        tasks = make_tasks(m, DetectOptions(), size, slots)
        flat = [(t.robot, p) for t in tasks for p, _ in t.logs]
        assert flat == [(r.name, lg.path) for r in robots for lg in r.logs]  # order, no loss
        limit = size or -(-12 // (4 * slots))
        assert all(1 <= len(t.logs) <= limit for t in tasks)
        assert len({t.key for t in tasks}) == len(tasks)
    with pytest.raises(InputError):
        make_tasks(m, DetectOptions(), -1)


def test_report_exit_codes():
    from ursafe.errors import CoverageError, SolverError, most_severe
    from ursafe.fleet.replay import error_exit_code, report_exit_code

    ev = [{"t_start": 1.0}]
    assert report_exit_code({"events": [], "combos": {}, "baseline": None}) == 0
    assert report_exit_code({"events": ev}) == 1
    assert report_exit_code({"events": [], "combos": {"a+b": {"events": ev}}}) == 1
    assert report_exit_code({"events": [], "baseline": {"thresholded": True, "events": ev}}) == 1
    assert report_exit_code({"events": [], "baseline": {"thresholded": False, "events": ev}}) == 0
    assert report_exit_code({"events": ev, "exit_code": 3}) == 3
    assert error_exit_code(CoverageError("short")) == 3
    assert error_exit_code(SolverError("x")) == 4
    assert error_exit_code(OSError("truncated")) == 4
    assert error_exit_code(ZeroDivisionError()) == 5
    assert most_severe([0, 1, 4, 1]) == 4


# --------------------------------------------------------------------------- small fleet, fast


@pytest.fixture(scope="module")
def small_fleet(tmp_path_factory):
    # short runs: the thresholds do not cover the task (false positives), which does not
    # matter here: the fleet must give what detect gives
    return _simulate(
        tmp_path_factory.mktemp("small") / "sim", robots=1, logs=2, seed=7, duration=4.0, free=4.0
    )


def _detect_json(model: Path, log: Path, th: Path) -> tuple[dict, int]:
    r = CliRunner().invoke(
        main, ["detect", str(model), str(log), "--thresholds", str(th), "--json"],
        catch_exceptions=False,
    )  # fmt: skip
    return json.loads(r.stdout), r.exit_code


def _expected_rows(manifest_dir: Path, robot: dict, log_rel: str) -> tuple[dict[str, list], int]:
    rep, code = _detect_json(
        manifest_dir / robot["model"], manifest_dir / log_rel, manifest_dir / robot["thresholds"]
    )
    out = {"detector": rep["events"], "combined": rep["combined"]}
    b = rep.get("baseline")
    out["baseline"] = b["events"] if b and b["thresholded"] else []
    return out, code


def _log_codes(out: Path) -> dict[str, int]:
    import csv

    with (out / "logs.csv").open() as fh:
        return {row["log"]: int(row["exit_code"]) for row in csv.DictReader(fh)}


def _compare(
    events: list[dict], sim_dir: Path, manifest_robots: list[dict], codes: dict, skip=()
) -> int:
    """Compare the fleet's events and per-log exit codes with `ursafe detect` log by log."""
    n = 0
    for robot in manifest_robots:
        for lg in robot["logs"]:
            path = str(sim_dir / lg["path"])
            if lg["path"] in skip:
                assert not [e for e in events if e["log"] == path]
                continue
            want, code = _expected_rows(sim_dir, robot, lg["path"])
            assert codes[path] == code
            for kind, evs in want.items():
                got = [e for e in events if e["log"] == path and e["kind"] == kind]
                assert len(got) == len(evs), (path, kind)
                for g, w in zip(got, evs, strict=True):
                    assert g["t_start"] == w["t_start"] and g["t_end"] == w["t_end"]
                    assert g["joints"] == ",".join(map(str, w["joints"]))
                    assert g["peak_joint"] == w["peak_joint"]
                    assert abs(g["peak"] - w["peak"]) <= 1e-12 * max(1.0, abs(w["peak"]))
                    if kind == "detector":
                        assert g["detector"] == w["observer"]
                    n += 1
    return n


def test_simulate_fleet_writes_a_runnable_fleet(small_fleet):
    from ursafe.experiment.log import read_log
    from ursafe.fleet.manifest import read_manifest

    m = read_manifest(small_fleet)
    sched = json.loads((small_fleet.parent / "schedule.json").read_text())
    assert m.n_logs == 2 and len(sched["logs"]) == 2
    n_contacts = 0
    for rel, entry in sched["logs"].items():
        log = read_log(small_fleet.parent / rel)
        assert log.attrs["start_time"] == entry["start"]
        sim = json.loads(log.attrs["simulation"])
        assert sim["collisions"] == entry["collisions"]  # the schedule is the log's
        assert bool(np.any(log.collision)) == bool(entry["collisions"])
        n_contacts += len(entry["collisions"])
    assert n_contacts >= 1
    model = json.loads((small_fleet.parent / "arm01" / "model.json").read_text())
    truth = np.asarray(model["provenance"]["pi_truth"])
    assert not np.allclose(model["pi"], truth)  # an identification error
    assert np.allclose(model["pi"], truth, rtol=0.2)


def test_serial_fleet_equals_detect_per_log_parquet(small_fleet, tmp_path):
    from ursafe.fleet.report import read_events

    out = tmp_path / "out"
    r = _cli("fleet", str(small_fleet), "-o", str(out), "--serial", "--format", "parquet", "--json")
    s = json.loads(r.stdout)
    assert r.exit_code == s["exit_code"] == (1 if s["status"]["collision"] else 0)
    assert s["status"]["failed"] == 0 and s["n_logs"] == 2
    events = read_events(out / "events.parquet")
    sched = json.loads((small_fleet.parent / "schedule.json").read_text())
    assert s["robot_hours"] == pytest.approx(2 * 4.0 / 3600, rel=1e-3)
    robots = _manifest_robots(small_fleet)
    n = _compare(events, small_fleet.parent, robots, _log_codes(out))
    assert n == len(events) - sum(e["kind"] == "dual" for e in events)
    assert (out / "fleet.png").stat().st_size > 0
    assert len(sched["logs"]) == len((out / "logs.csv").read_text().splitlines()) - 1


def test_throughput_excludes_the_cluster_start(small_fleet, monkeypatch):
    """The replay time excludes the cluster's start and warm-up, reported apart; the
    throughput is the robot-hours over the replay time; the parts add up to the wall."""
    import contextlib

    from ursafe.fleet import workflow
    from ursafe.fleet.execute import run_tasks
    from ursafe.fleet.replay import DetectOptions
    from ursafe.fleet.report import report_markdown, summary

    class FakeClient:
        def nthreads(self):
            return {"w1": 1}

    @contextlib.contextmanager
    def slow_cluster(*_args, **_kw):
        time.sleep(0.6)  # the cluster's start
        yield FakeClient()

    def slow_warmup(*_args, **_kw):
        time.sleep(0.3)
        return []

    monkeypatch.setattr(workflow, "open_client", slow_cluster)
    monkeypatch.setattr(workflow, "prepare_workers", slow_warmup)
    monkeypatch.setattr(workflow, "run_tasks", lambda tasks, _c, say: run_tasks(tasks, None, say))
    res = workflow.run_fleet(small_fleet, workflow.FleetSettings(workers=1), DetectOptions())
    s = summary(res, [])
    assert s["setup_s"] >= 0.9 and s["setup_s"] == pytest.approx(
        res.timings["cluster_start"] + res.timings["warmup"]
    )
    assert s["replay_s"] == res.timings["replay"] > 0
    assert s["setup_s"] + s["replay_s"] <= s["wall_s"] < s["setup_s"] + s["replay_s"] + 0.5
    assert s["robot_hours"] > 0
    assert s["robot_hours_per_minute"] == pytest.approx(s["robot_hours"] / (s["replay_s"] / 60))
    text = report_markdown(s, {})
    assert f"replay {s['replay_s']:.1f} s: {s['robot_hours_per_minute']:.3f} robot-hours" in text
    assert f"not counted: {s['setup_s']:.1f} s of cluster start" in text
    # serial: nothing to start, the throughput over the replay too
    res = workflow.run_fleet(small_fleet, workflow.FleetSettings(serial=True), DetectOptions())
    s = summary(res, [])
    assert s["setup_s"] == 0.0 and s["replay_s"] <= s["wall_s"]
    assert s["robot_hours_per_minute"] == pytest.approx(s["robot_hours"] / (s["replay_s"] / 60))


def _manifest_robots(manifest: Path) -> list[dict]:
    from ursafe.io import read_toml

    return read_toml(manifest)["robot"]


def test_fleet_refuses_bad_inputs_without_output(small_fleet, tmp_path):
    out = tmp_path / "o"
    r = _cli("fleet", str(small_fleet), "-o", str(out), "--serial",
             "--plot", str(small_fleet.parent / "arm01" / "model.json"))  # fmt: skip
    assert r.exit_code == 4 and "is one of the fleet's input files" in r.stderr
    assert not out.exists()
    bad = tmp_path / "bad.toml"
    bad.write_text("[[robot]\n")
    r = _cli("fleet", str(bad), "-o", str(out), "--serial")
    assert r.exit_code == 4 and str(bad) in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = _cli("fleet", str(small_fleet), "-o", str(out), "--scheduler", "nonsense::")
    assert r.exit_code == 2


def test_unreachable_scheduler_fails_fast(tmp_path):
    import socket

    pytest.importorskip("distributed")
    manifest = tmp_path / "m.toml"
    manifest.write_text('[[robot]]\nname = "a"\nmodel = "m"\nthresholds = "t"\nlogs = ["x.h5"]\n')
    with socket.socket() as s:  # a loopback port that nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    args = ["fleet", str(manifest), "-o", str(tmp_path / "o"),
            "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout"]  # fmt: skip
    # the first call imports Dask's client code (seconds on a loaded machine): it need
    # not wait the whole timeout too
    assert _cli(*args, "0.2").exit_code == 4
    t0 = time.perf_counter()
    r = _cli(*args, "1.5")
    wall = time.perf_counter() - t0
    assert r.exit_code == 4
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("error: --scheduler") and "no Dask scheduler answered" in lines[-1]
    assert wall < 5.0  # the 1.5 s timeout, and little more
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------- the acceptance run


@pytest.mark.slow
def test_fleet_on_two_workers_equals_detect_per_log(tmp_path):
    """21 simulated logs (3 arms x 7), one corrupted, on a local cluster of 2 workers:
    the events of `ursafe detect` run log by log; the corrupted log is reported and
    the others are replayed."""
    pytest.importorskip("distributed")
    manifest = _simulate(tmp_path / "sim", robots=3, logs=7, seed=11)
    robots = _manifest_robots(manifest)
    bad_rel = robots[1]["logs"][3]["path"]
    _corrupt(manifest.parent / bad_rel)
    out = tmp_path / "out"
    r = _cli("fleet", str(manifest), "-o", str(out), "--workers", "2", "--group-size", "2",
             "--json")  # fmt: skip
    s = json.loads(r.stdout)
    assert s["n_logs"] == 21 and s["status"]["failed"] == 1 and s["n_tasks"] == 12
    assert r.exit_code == s["exit_code"] == 4  # a bad log outranks a collision
    (fail,) = s["failures"]
    assert fail["log"] == str(manifest.parent / bad_rel) and fail["exit_code"] == 4
    assert fail["error"] and "\n" not in fail["error"]
    assert s["worker_processes"] == 2 and s["where"].startswith("a local Dask cluster")
    assert s["model_loads"] <= 2 * 3 < s["n_tasks"]  # once per worker and model
    assert [w["blas_threads"] for w in s["worker_info"]] == [1, 1]  # BLAS pinned
    from ursafe.fleet.report import read_events

    events = read_events(out / "events.csv")
    n = _compare(events, manifest.parent, robots, _log_codes(out), skip={bad_rel})
    assert n == len(events) - sum(e["kind"] == "dual" for e in events)
    assert n > 0
    logs_csv = (out / "logs.csv").read_text().splitlines()
    assert len(logs_csv) == 22 and sum(",failed,4," in line for line in logs_csv) == 1


def test_missing_extras_are_one_line_errors_naming_them(monkeypatch, tmp_path):
    import sys

    from ursafe.errors import UrsafeError
    from ursafe.fleet.execute import require_dask
    from ursafe.fleet.report import write_events

    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails
    with pytest.raises(UrsafeError, match=r"ursafe\[fleet\]"):
        require_dask()
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    with pytest.raises(UrsafeError, match=r"ursafe\[tables\]"):
        write_events([], tmp_path / "e.parquet", "parquet")
    assert not (tmp_path / "e.parquet").exists()
    manifest = tmp_path / "m.toml"
    manifest.write_text('[[robot]]\nname = "a"\nmodel = "m"\nthresholds = "t"\nlogs = ["x.h5"]\n')
    r = _cli("fleet", str(manifest), "-o", str(tmp_path / "o"), "--workers", "1")
    assert r.exit_code == 4 and "ursafe[fleet]" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_log_too_short_to_evaluate_is_not_evaluated_and_the_rest_goes_on(small_fleet, tmp_path):
    from ursafe.experiment.log import read_log, write_log

    sim = small_fleet.parent
    log = read_log(sim / "arm01/logs/arm01-001.h5")
    write_log(tmp_path / "short.h5", log.select(slice(0, 50)))  # 0.5 s < the 1 s warm-up
    manifest = tmp_path / "m.csv"
    manifest.write_text(
        "robot,model,thresholds,log\n"
        f"arm01,{sim}/arm01/model.json,{sim}/arm01/thresholds.json,{tmp_path}/short.h5\n"
        f"arm01,{sim}/arm01/model.json,{sim}/arm01/thresholds.json,{sim}/arm01/logs/arm01-002.h5\n"
    )
    r = _cli("fleet", str(manifest), "-o", str(tmp_path / "out"), "--serial", "--json")
    s = json.loads(r.stdout)
    assert r.exit_code == s["exit_code"] == 3  # outranks a collision in the other log
    assert s["status"]["not evaluated"] == 1 and s["status"]["failed"] == 0
    (f,) = s["failures"]
    assert f["log"] == str(tmp_path / "short.h5") and f["status"] == "not evaluated"
    assert _log_codes(tmp_path / "out")[f"{sim}/arm01/logs/arm01-002.h5"] in (0, 1)


def test_replay_group_uses_a_many_logs_replay_only_when_it_takes_every_setting(
    small_fleet, monkeypatch
):
    from ursafe.detection import engine as pipeline
    from ursafe.detection.thresholds.file import read_thresholds
    from ursafe.estimation.model_file import load_model
    from ursafe.experiment.log import read_log
    from ursafe.fleet.replay import DetectOptions, replay_group

    sim = small_fleet.parent
    th = read_thresholds(sim / "arm01/thresholds.json")
    mf = load_model(sim / "arm01/model.json")
    model, gains = mf.dynamics(th.get("friction_eps")), mf.drive_gains
    logs = [(str(p), read_log(p)) for p in sorted((sim / "arm01/logs").glob("*.h5"))]
    opts = DetectOptions()

    def partial(model, gains, logs, thresholds, labels=None, log_names=None):  # too few settings
        raise AssertionError("must not be called")

    # detect_logs takes every setting of detect: the many-logs replay is used, and it
    # gives the per-log replay's events (times and joints exactly, peaks to 1e-12)
    batch, how = replay_group(model, gains, th, logs, opts, mf.pi)
    assert how == "detect_logs"
    real = pipeline.detect_logs
    monkeypatch.setattr(pipeline, "detect_logs", partial)
    want, how = replay_group(model, gains, th, logs, opts, mf.pi)
    assert how == "detect_log" and all(isinstance(r, dict) for r in want)
    for a, b in zip(batch, want, strict=True):
        assert [(e["t_start"], e["t_end"], e["joints"]) for e in a["events"]] == [
            (e["t_start"], e["t_end"], e["joints"]) for e in b["events"]
        ]
        for ea, eb in zip(a["events"], b["events"], strict=True):
            assert abs(ea["peak"] - eb["peak"]) <= 1e-12 * max(1.0, abs(eb["peak"]))
    monkeypatch.setattr(pipeline, "detect_logs", real)
    calls = []

    def full(model, gains, logs, thresholds, log_names=None, errors="raise", **kw):
        calls.append(errors)
        out = [pipeline.detect_log(model, gains, lg, thresholds, log_name=n, **kw)[0]
               for lg, n in zip(logs, log_names, strict=True)]  # fmt: skip
        out[0] = {"log": log_names[0], "error": "bad samples", "exit_code": 3}
        return out

    monkeypatch.setattr(pipeline, "detect_logs", full, raising=False)
    got, how = replay_group(model, gains, th, logs, opts, mf.pi)
    assert how == "detect_logs" and calls == ["report"]
    assert isinstance(got[0], Exception) and got[0].exit_code == 3
    assert got[1] == want[1]


def test_simulate_fleet_refuses_without_writing(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[simulate_fleet]\nslot = 0.6\n")  # no room for a contact
    r = _cli("simulate-fleet", "1", "-o", str(tmp_path / "f"), "-c", str(cfg))
    assert r.exit_code == 4 and "slot" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]  # no folder, no temp
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("x")
    r = _cli("simulate-fleet", "1", "-o", str(tmp_path / "full"))
    assert r.exit_code == 4 and "not empty" in r.stderr
    assert [p.name for p in (tmp_path / "full").iterdir()] == ["keep.txt"]


@pytest.mark.slow
def test_local_cluster_gives_the_serial_result(small_fleet, tmp_path):
    """The small fleet on a local Dask cluster: the same tables as in one process."""
    pytest.importorskip("distributed")
    for name, extra in (
        ("serial", ["--serial"]),
        ("dask", ["--workers", "2", "--group-size", "1"]),
    ):
        r = _cli("fleet", str(small_fleet), "-o", str(tmp_path / name), *extra)
        assert r.exit_code in (0, 1), r.stderr
    assert (tmp_path / "dask/events.csv").read_text() == (
        tmp_path / "serial/events.csv"
    ).read_text()
    assert (tmp_path / "dask/logs.csv").read_text() == (tmp_path / "serial/logs.csv").read_text()
    s = json.loads((tmp_path / "dask/summary.json").read_text())
    assert s["n_tasks"] == 2 and s["where"] == "a local Dask cluster of 2 worker(s)"


def test_real_csv_logs_through_a_csv_manifest_equal_detect(real_data, tmp_path):
    """The real UR10e collision logs (UR CSV, a glob in a CSV manifest): detect's events."""
    from ursafe.config import PROJECT_DIR
    from ursafe.fleet.report import read_events

    model = PROJECT_DIR / "docs/results-real/identify/model.json"
    if not model.is_file():
        pytest.skip(f"{model} not found (make reproduce-real)")
    th = tmp_path / "th.json"
    free = real_data / "collision" / "collision_free.csv"
    r = _cli("thresholds", str(model), str(free), "-o", str(th))
    assert r.exit_code == 0, r.stderr
    manifest = tmp_path / "m.csv"
    manifest.write_text(
        f"robot,model,thresholds,log\nur10e,{model},{th},{real_data}/collision/*.csv\n"
    )
    out = tmp_path / "out"
    r = _cli("fleet", str(manifest), "-o", str(out), "--serial")
    codes = _log_codes(out)
    assert len(codes) == 3 and r.exit_code == max(codes.values())
    robot = {"model": str(model), "thresholds": str(th), "logs": []}
    robot["logs"] = [{"path": str(p)} for p in sorted((real_data / "collision").glob("*.csv"))]
    n = _compare(read_events(out / "events.csv"), Path("/"), [robot], codes)
    assert n > 0


def test_a_robot_with_a_bad_model_fails_its_logs_only(small_fleet, tmp_path):
    sim = small_fleet.parent
    bad_model = tmp_path / "model.json"
    bad_model.write_text('{"schema": "ursafe-model/1", "pi": [1, 2]}')
    log = f"{sim}/arm01/logs/arm01-001.h5"
    manifest = tmp_path / "m.csv"
    manifest.write_text(
        "robot,model,thresholds,log\n"
        f"good,{sim}/arm01/model.json,{sim}/arm01/thresholds.json,{log}\n"
        f"bad,{bad_model},{sim}/arm01/thresholds.json,{sim}/arm01/logs/arm01-002.h5\n"
        f"gone,{sim}/arm01/model.json,{sim}/arm01/thresholds.json,{tmp_path}/missing.h5\n"
    )
    r = _cli("fleet", str(manifest), "-o", str(tmp_path / "out"), "--serial", "--json")
    s = json.loads(r.stdout)
    assert r.exit_code == s["exit_code"] == 4
    assert s["status"]["failed"] == 2 and s["n_logs"] == 3
    errors = {f["robot"]: f["error"] for f in s["failures"]}
    assert str(bad_model) in errors["bad"] and "missing.h5" in errors["gone"]
    assert all("\n" not in e for e in errors.values())
    assert _log_codes(tmp_path / "out")[log] in (0, 1)  # the good robot was replayed


def test_a_scheduler_without_workers_fails_with_one_line(tmp_path):
    distributed = pytest.importorskip("distributed")
    manifest = tmp_path / "m.toml"
    manifest.write_text('[[robot]]\nname = "a"\nmodel = "m"\nthresholds = "t"\nlogs = ["x.h5"]\n')
    with distributed.LocalCluster(
        n_workers=0, processes=False, protocol="tcp://", host="127.0.0.1", dashboard_address=":0"
    ) as cluster:  # a scheduler, no worker
        t0 = time.perf_counter()
        r = _cli("fleet", str(manifest), "-o", str(tmp_path / "o"),
                 "--scheduler", cluster.scheduler_address, "--connect-timeout", "1")  # fmt: skip
        wall = time.perf_counter() - t0
    assert r.exit_code == 4 and "has no worker" in r.stderr.strip().splitlines()[-1]
    assert wall < 8.0 and not (tmp_path / "o").exists()


def test_the_model_is_loaded_once_per_process_and_again_when_it_changes(small_fleet, tmp_path):
    import os
    import shutil

    from ursafe.fleet import replay

    model = tmp_path / "model.json"
    shutil.copy(small_fleet.parent / "arm01" / "model.json", model)
    (a, _, _), loaded = replay.cached_model(str(model), 0.01)
    assert loaded
    (b, _, _), loaded = replay.cached_model(str(model), 0.01)
    assert not loaded and b is a
    st = model.stat()
    os.utime(model, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # the file changed
    (c, _, _), loaded = replay.cached_model(str(model), 0.01)
    assert loaded and c is not a
