"""Fail-safe, second round, offline half (continued): no output replaces an input named
anywhere, no robot program beyond the hard limits, bounded log readers, fleet tasks that
isolate a bad log, and honest messages, warnings and exit codes.

Every case ends with the documented exit code (docs/formats.md, "Exit codes"), one
``error:`` line naming the file and the problem, no traceback, and its inputs untouched.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.cli.main import main
from ursafe.errors import EXIT_BAD_INPUT, EXIT_OK

ROOT = Path(__file__).resolve().parents[2]
VALIDATION = ROOT / "trajectories" / "validation.json"


def run(*args: object, env: dict[str, str] | None = None):
    return CliRunner().invoke(main, [str(a) for a in args], env=env)


def digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def one_error(r, code: int, *fragments: str) -> str:
    """Exit ``code``, exactly one ``error:`` line holding ``fragments``, no traceback."""
    text = r.output
    assert r.exit_code == code, (r.exit_code, text)
    assert "Traceback" not in text and "np.float64" not in text, text
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    errors = [ln for ln in text.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1, text
    for f in fragments:
        assert f in errors[0], (f, errors[0])
    return errors[0]


def small_log(n: int = 400, rate: float = 100.0, **kw):
    """A plausible resting ``Log`` of ``n`` samples (no simulation: fast)."""
    from ursafe.experiment.log import Log

    t = np.arange(n) / rate
    q = np.tile([0.0, -1.57, 0.0, -1.57, 0.0, 0.0], (n, 1)) + 1e-3 * np.sin(t)[:, None]
    qd = 1e-3 * np.cos(t)[:, None] * np.ones((1, 6))
    return Log(t=t, q=q, qd=qd, current=np.full((n, 6), 0.5), **kw)


@pytest.fixture
def data_dir(tmp_path):
    """A folder of 'recorded logs' and a config naming it in [identify] data_dir."""
    d = tmp_path / "DIR"
    d.mkdir()
    (d / "run1.csv").write_text("1,2,3\n")
    (d / "sub").mkdir()
    (d / "sub" / "run2.csv").write_text("4,5,6\n")
    cfg = tmp_path / "my.toml"
    cfg.write_text(
        f'[identify]\nsource = "logs"\ndata_dir = "{d}"\nidentification = "run1.csv"\n'
        'validation = "sub/run2.csv"\n'
    )
    return d, cfg


# --------------------------------------------------------------------------- 1. outputs


@pytest.mark.parametrize("command", ["identify", "run", "crossval"])
def test_output_folder_named_by_the_config_is_refused(data_dir, command):
    """`ursafe identify -c my.toml -o DIR` with `[identify] data_dir = DIR`: exit 4, DIR kept."""
    d, cfg = data_dir
    before = digest(d)
    r = run(command, "-c", cfg, "-o", d)
    one_error(r, EXIT_BAD_INPUT, str(d.name), "[identify] data_dir", "untouched")
    assert digest(d) == before


def test_output_folder_above_the_data_folder_is_refused(data_dir, tmp_path):
    d, cfg = data_dir
    before = digest(d)
    r = run("identify", "-c", cfg, "-o", tmp_path)
    one_error(r, EXIT_BAD_INPUT, "contains the input", "untouched")
    assert digest(d) == before


def test_output_folder_given_by_the_environment_is_refused(tmp_path):
    """`[identify] data_dir = "$URSAFE_DATA"` (configs/ur10e-real.toml) and -o that folder."""
    d = tmp_path / "real"
    d.mkdir()
    (d / "log.csv").write_text("1\n")
    before = digest(d)
    r = run("identify", "-c", ROOT / "configs" / "ur10e-real.toml", "-o", d,
            env={"URSAFE_DATA": str(d)})  # fmt: skip
    one_error(r, EXIT_BAD_INPUT, "untouched")
    assert digest(d) == before
    r = run("reproduce-real", "--data", d, "-o", d)
    one_error(r, EXIT_BAD_INPUT, "untouched")
    assert digest(d) == before


def test_reproduce_output_holding_a_config_input_is_refused(tmp_path):
    traj = tmp_path / "out" / "task.json"
    traj.parent.mkdir()
    traj.write_bytes(VALIDATION.read_bytes())
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[reproduce]\ntask_trajectory = "{traj}"\n')
    r = run("reproduce", "-c", cfg, "-o", tmp_path / "out")
    one_error(r, EXIT_BAD_INPUT, "[reproduce] task_trajectory", "contains the input")
    assert traj.read_bytes() == VALIDATION.read_bytes()


def test_file_output_equal_to_a_config_input_is_refused(data_dir):
    """A command writing one file: the file a config value names is not replaced."""
    d, cfg = data_dir
    before = digest(d)
    r = run("simulate", VALIDATION, "-c", cfg, "--duration", "1", "-o", d / "run1.csv")
    one_error(r, EXIT_BAD_INPUT, "run1.csv", "[identify] identification")
    assert digest(d) == before


def test_output_beside_the_inputs_is_allowed(data_dir, tmp_path):
    """Only replacing an input is refused: a new file in the data folder is fine."""
    d, cfg = data_dir
    r = run("simulate", VALIDATION, "-c", cfg, "--duration", "0.5", "-o", d / "new.h5")
    assert r.exit_code == 0, r.output
    assert (d / "run1.csv").read_text() == "1,2,3\n"


def test_library_workflow_checks_its_data_dir(data_dir):
    """`run_identify(cfg, DIR, data_dir=DIR)` from Python: refused before any work."""
    from ursafe.config import load_config
    from ursafe.outputs import OutputError
    from ursafe.workflows.identify import run_identify

    d, cfg = data_dir
    before = digest(d)
    with pytest.raises(OutputError, match="data_dir"):
        run_identify(load_config(cfg), d, None, data_dir=d)
    with pytest.raises(OutputError, match=r"\[identify\] identification"):
        run_identify(load_config(cfg), d / "run1.csv", None, data_dir=d)
    assert digest(d) == before


def test_check_outputs_unit(tmp_path):
    from ursafe.outputs import OutputError, check_outputs, config_inputs
    from ursafe.settings import Settings

    a = tmp_path / "a.h5"
    a.write_text("x")
    link = tmp_path / "link.h5"
    link.symlink_to(a)
    with pytest.raises(OutputError, match="LOG"):
        check_outputs([("-o", link)], [("LOG", a)])
    check_outputs([("-o", tmp_path / "b.h5")], [("LOG", a)])
    with pytest.raises(OutputError, match="contains"):
        check_outputs([("-o", tmp_path)], [("LOG", a)], replaces_folder=True)
    check_outputs([("-o", tmp_path)], [("LOG", a)])  # a folder written into, not replaced
    found = config_inputs(
        Settings.from_config({"identify": {"jointwise": ["a.h5", "missing.h5"]}}), [tmp_path]
    )
    assert [f for f in found if f[1].parent == tmp_path] == [
        ("[identify] jointwise[0]", tmp_path / "a.h5")
    ]


def test_fleet_manifest_log_inside_the_output_is_refused(tmp_path):
    """A manifest entry named like an output of `ursafe fleet` is not overwritten."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "logs.csv").write_text("precious\n")
    for name in ("model.json", "th.json"):
        (tmp_path / name).write_text("{}")
    man = tmp_path / "fleet.toml"
    man.write_text(
        '[[robot]]\nname = "a"\nmodel = "model.json"\nthresholds = "th.json"\n'
        'logs = ["out/logs.csv"]\n'
    )
    r = run("fleet", man, "-o", out, "--serial")
    one_error(r, EXIT_BAD_INPUT, "logs.csv", "input")
    assert (out / "logs.csv").read_text() == "precious\n"


# --------------------------------------------------------------------------- 2. export


def _export(tmp_path, *extra, traj=VALIDATION, cfg_text: str | None = None):
    out = tmp_path / "p.script"
    args = ["trajectory", "export", traj, "--urscript", "-o", out, *extra]
    if cfg_text is not None:
        cfg = tmp_path / "x.toml"
        cfg.write_text(cfg_text)
        args += ["-c", cfg]
    return run(*args), out


@pytest.mark.parametrize(
    "extra, cfg_text, fragments",
    [
        (["--kp", "1e6"], None, ["kp (--kp) = 1e+06", "10 1/s"]),
        (["--kp", "-1"], None, ["kp (--kp) = -1"]),
        (["--dt", "0.0005"], None, ["dt (--dt)", "0.002 s"]),
        ([], "[trajectory]\nmovej_speed = 5.0\n", ["movej_speed", "2.0944 rad/s"]),
        ([], "[trajectory]\nmovej_acc = 100.0\n", ["movej_acc", "40 rad/s^2"]),
        ([], "[trajectory]\nurscript_kp = 50.0\n", ["urscript_kp", "10 1/s"]),
    ],
    ids=["kp-1e6", "kp-negative", "dt-below-cycle", "movej-speed", "movej-acc", "config-kp"],
)
def test_export_refuses_program_values_beyond_the_hard_limits(tmp_path, extra, cfg_text, fragments):
    r, out = _export(tmp_path, *extra, cfg_text=cfg_text)
    one_error(r, EXIT_BAD_INPUT, *fragments, "no program was written")
    assert not out.exists()


def test_export_refuses_the_trajectory_files_own_qdd_max(tmp_path):
    """`qdd_max = 1000` in the trajectory file would be written as speedj's acceleration."""
    import json

    doc = json.loads(VALIDATION.read_text())
    doc["limits"]["qdd_max"] = [1000.0] * 6
    bad = tmp_path / "fast.json"
    bad.write_text(json.dumps(doc))
    r, out = _export(tmp_path, traj=bad)
    one_error(r, EXIT_BAD_INPUT, "fast.json", "qdd_max", "1000", "40 rad/s^2")
    assert not out.exists()


def test_export_within_the_limits_writes_the_values(tmp_path):
    r, out = _export(tmp_path, "--kp", "2")
    assert r.exit_code == EXIT_OK, r.output
    text = out.read_text()
    assert re.search(r"local kp = 2\.0$", text, re.M)
    assert re.search(r"local amax = 2\.5$", text, re.M)  # the file's largest qdd_max


def test_to_urscript_checks_without_a_robot():
    """The library call too: the UR10e's limits by default."""
    from ursafe.errors import InputError
    from ursafe.trajectory import load_trajectory
    from ursafe.trajectory.urscript import to_urscript

    traj = load_trajectory(VALIDATION)
    for kw in ({"kp": 1e6}, {"movej_speed": 10.0}, {"movej_acc": 1e3}, {"dt": 1e-4},
               {"kp": float("nan")}, {"cycles": 10**9}):  # fmt: skip
        with pytest.raises(InputError, match="no program was written"):
            to_urscript(traj, **kw)


# --------------------------------------------------------------------------- 3. readers


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _log_with_extra(path: Path, **ds_kw) -> Path:
    """A valid small log plus a dataset 'junk' declared as ``ds_kw`` (no data written)."""
    from ursafe.experiment.log import write_log

    write_log(path, small_log())
    with h5py.File(path, "a") as f:
        f.create_dataset("junk", **ds_kw)
    return path


def test_a_huge_compressed_extra_is_never_read(tmp_path):
    """A few-kB file declaring a 4 GiB compressed extra: the log is read without it."""
    from ursafe.errors import InputError
    from ursafe.experiment.importers import load_any_log

    p = _log_with_extra(tmp_path / "bomb.h5", shape=(2**29,), dtype="f8", chunks=(2**20,),
                        compression="gzip", fillvalue=0.0)  # fmt: skip
    assert p.stat().st_size < 5e6
    rss0 = _peak_rss_mb()
    log, _ = load_any_log(p)
    assert log.q.shape == (400, 6) and "junk" in log.extras
    assert _peak_rss_mb() - rss0 < 500  # the 4 GiB were not allocated
    with pytest.raises(InputError, match=r"'junk' declares 4 GiB .* holds 0 B"):
        log.extras["junk"]  # used: checked against the file's size first, refused
    assert _peak_rss_mb() - rss0 < 500


@pytest.mark.parametrize(
    "name, shape",
    [("t", (6 * 2**40,)), ("q", (2**40, 6)), ("junk", (2**42, 12))],
    ids=["t-48TiB", "q-mismatched", "extra-48TiB"],
)
def test_a_48_tib_declaration_exits_4(tmp_path, name, shape):
    from ursafe.experiment.log import write_log

    p = tmp_path / "huge.h5"
    log = small_log()
    write_log(p, log)
    with h5py.File(p, "a") as f:
        if name in f:
            del f[name]
        f.create_dataset(name, shape=shape, dtype="f8", chunks=(1024,) + shape[1:],
                         maxshape=(None,) + shape[1:])  # fmt: skip
    r = run("process", p, "-o", tmp_path / "p.h5")
    one_error(r, EXIT_BAD_INPUT, "huge.h5", f"'{name}'")
    assert not (tmp_path / "p.h5").exists()


def test_external_storage_is_refused(tmp_path):
    """A dataset stored in another file (here /etc/hostname-like raw data) is no log's."""
    from ursafe.errors import InputError
    from ursafe.experiment.log import read_log, write_log

    raw = tmp_path / "raw.bin"
    raw.write_bytes(np.zeros(400, dtype="f8").tobytes())
    p = tmp_path / "ext.h5"
    write_log(p, small_log())
    with h5py.File(p, "a") as f:
        del f["t"]
        f.create_dataset("t", shape=(400,), dtype="f8", external=[(str(raw), 0, 3200)])
    with pytest.raises(InputError, match="outside the file"):
        read_log(p)


def test_lazy_extras_behave_like_a_dict(tmp_path):
    from ursafe.experiment.log import read_log, write_log

    log = small_log()
    log.extras["vendor/notes"] = np.arange(400)
    log.extras["extra"] = np.ones((400, 3))
    write_log(tmp_path / "a.h5", log)
    got = read_log(tmp_path / "a.h5")
    assert set(got.extras) == {"vendor/notes", "extra"}
    assert dict(got.extras)["extra"].shape == (400, 3)
    np.testing.assert_array_equal(got.extras["vendor/notes"], np.arange(400))
    part = got.select(slice(0, 10))
    assert part.extras["extra"].shape == (10, 3)
    write_log(tmp_path / "b.h5", got)  # every extra written back
    assert set(read_log(tmp_path / "b.h5").extras) == {"vendor/notes", "extra"}


def test_fleet_isolates_a_log_that_kills_its_worker(monkeypatch):
    """A lost task is replayed one log per task: only the killer log is failed."""
    pytest.importorskip("distributed")
    from ursafe.fleet import execute
    from ursafe.fleet.replay import DetectOptions, LogResult, Task, TaskResult

    def fake_gather(tasks, client, report):
        out = {}
        for t in tasks:
            if any("killer" in p for p, _ in t.logs):
                out[t.key] = execute._lost(t, RuntimeError("KilledWorker: memory limit"))
            else:
                out[t.key] = TaskResult(
                    t.key, "w1", [LogResult(t.robot, p, s, 0, "clear") for p, s in t.logs],
                    0.1, True, "detect_log",
                )  # fmt: skip
            report(out[t.key])
        return out

    monkeypatch.setattr(execute, "_gather", fake_gather)
    logs = (("a.h5", None), ("killer.h5", None), ("c.h5", None))
    task = Task("k1", "arm", "m.json", "th.json", logs, DetectOptions())
    other = Task("k2", "arm", "m.json", "th.json", (("d.h5", None),), DetectOptions())
    said: list[str] = []
    res = execute.run_tasks([task, other], client=object(), progress=said.append)
    assert [r.key for r in res] == ["k1", "k2"]
    status = {lr.log: lr.status for r in res for lr in r.logs}
    assert status == {"a.h5": "clear", "killer.h5": "failed", "c.h5": "clear", "d.h5": "clear"}
    killer = next(lr for lr in res[0].logs if lr.log == "killer.h5")
    assert "killer.h5" in killer.error and "alone" in killer.error
    assert any("one per task" in s for s in said)


# --------------------------------------------------------------------------- 4. warnings


@pytest.mark.parametrize(
    "change, fragment",
    [
        ({"t": "ms"}, "looks like milliseconds"),
        ({"robot": ""}, 'robot = ""'),
        ({"attrs": {"recording": "open"}}, 'recording = "open"'),
    ],
    ids=["milliseconds", "empty-robot", "open-recording"],
)
def test_suspicious_logs_are_read_with_a_warning(tmp_path, change, fragment):
    import dataclasses

    from ursafe.experiment.importers import load_any_log
    from ursafe.experiment.log import write_log

    log = small_log(rate=500.0)
    if change.get("t") == "ms":
        change = {"t": log.t * 1000.0}
    write_log(tmp_path / "s.h5", dataclasses.replace(log, **change))
    _, notes = load_any_log(tmp_path / "s.h5")
    warn = [n for n in notes if n.startswith("warning:")]
    assert len(warn) == 1 and fragment in warn[0] and "s.h5" in warn[0], notes
    _, clean = load_any_log(_write_plain(tmp_path / "ok.h5", log))
    assert not [n for n in clean if n.startswith("warning:")]


def _write_plain(path: Path, log) -> Path:
    from ursafe.experiment.log import write_log

    write_log(path, log)
    return path


def test_labelled_calibration_log_warns():
    from ursafe.experiment.log import calibration_warnings

    lab = np.zeros(400, dtype=np.uint8)
    lab[100:150] = 1
    (w,) = calibration_warnings(small_log(collision=lab), "free.h5")
    assert "free.h5" in w and "collision labels are set" in w and "50 sample(s)" in w
    assert calibration_warnings(small_log(collision=np.zeros(400, np.uint8))) == []


# --------------------------------------------------------------------------- 5. messages, codes


def test_full_disk_exits_4_naming_the_file(tmp_path):
    """`ulimit -f` while an HDF5 log is written: exit 4, one line naming it, nothing left."""
    import subprocess
    import sys

    out = tmp_path / "big.h5"
    code = (
        "import resource, sys; resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000));"
        "from ursafe.cli.main import main; sys.argv = ['ursafe'] + sys.argv[1:]; main()"
    )
    r = subprocess.run(
        [sys.executable, "-c", code, "simulate", str(VALIDATION), "--duration", "4",
         "-o", str(out)],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )  # fmt: skip
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert r.returncode == EXIT_BAD_INPUT, r.stderr
    assert len(errors) == 1 and "big.h5" in errors[0] and "cannot write" in errors[0], r.stderr
    assert "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []  # no temporary file left behind


def test_write_error_unit(tmp_path):
    """An OSError while writing through atomic_path names the target, not the temp file."""
    import errno

    from ursafe.io import WriteError, atomic_path

    target = tmp_path / "x.json"
    with pytest.raises(WriteError, match=r"x\.json: cannot write it: No space left"):
        with atomic_path(target):
            raise OSError(errno.ENOSPC, "No space left on device")
    with pytest.raises(WriteError, match="x.json"):
        with atomic_path(target):
            raise RuntimeError("Can't write data (file write failed: errno = 28, error "
                               "message = 'No space left on device')")  # fmt: skip
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """The paper's model, a resting log and momentum thresholds fitted on it."""
    from ursafe.experiment.log import write_log
    from ursafe.testing.models import write_paper_model

    d = tmp_path_factory.mktemp("fitted")
    model = write_paper_model(d / "model.json")
    write_log(d / "free.h5", small_log(600))
    r = run("thresholds", model, d / "free.h5", "--observer", "momentum", "-o", d / "th.json")
    assert r.exit_code == 0, r.output
    return d


@pytest.mark.parametrize("key, value", [("margin", None), ("n_samples", {"a": 1}),
                                        ("observer", {"x": 1})])  # fmt: skip
def test_malformed_thresholds_file_exits_4(fitted, tmp_path, key, value):
    """A wrong type inside a thresholds file: exit 4 naming it, not an internal error."""
    import json

    doc = json.loads((fitted / "th.json").read_text())
    doc["detectors"]["momentum"][key] = value
    bad = tmp_path / "bad-th.json"
    bad.write_text(json.dumps(doc))
    r = run("detect", fitted / "model.json", fitted / "free.h5", "--thresholds", bad)
    one_error(r, EXIT_BAD_INPUT, "bad-th.json")


@pytest.mark.parametrize(
    "key, value",
    [("wf", {"a": 1}), ("c_pol", {"a": 1}), ("cond", [[1]]), ("provenance", "x"),
     ("limits", -1)],
)  # fmt: skip
def test_malformed_trajectory_file_exits_4(tmp_path, key, value):
    import json

    doc = json.loads(VALIDATION.read_text())
    doc[key] = value
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    r = run("trajectory", "export", bad, "--urscript", "-o", tmp_path / "p.script")
    one_error(r, EXIT_BAD_INPUT, "bad.json", key)
    assert not (tmp_path / "p.script").exists()


def test_messages_show_numbers_not_numpy_reprs(tmp_path):
    import dataclasses

    from ursafe.cli.common import plain_numbers
    from ursafe.experiment.log import write_log

    assert plain_numbers("t = np.float64(1.5), [np.int64(3)], np.True_") == "t = 1.5, [3], True"
    log = small_log()
    t = log.t.copy()
    t[5] = t[4]
    bad = tmp_path / "dup.h5"
    write_log(tmp_path / "ok.h5", log)
    with h5py.File(tmp_path / "ok.h5", "a") as f:
        f["t"][...] = t
    (tmp_path / "ok.h5").rename(bad)
    r = run("process", bad, "-o", tmp_path / "p.h5")
    line = one_error(r, EXIT_BAD_INPUT, "dup.h5", "not strictly increasing")
    assert "t[4] = 0.04" in line, line
    assert dataclasses.is_dataclass(log)


def test_exit_code_table_matches_errors_module():
    """docs/formats.md's table lists exactly the codes of ursafe.errors (6: drift too)."""
    import ursafe.errors as errors

    text = (ROOT / "docs" / "formats.md").read_text()
    section = text.split("## Exit codes", 1)[1].split("\n## ", 1)[0]
    documented = {int(m) for m in re.findall(r"^\| (\d+) \|", section, re.M)}
    codes = {v for k, v in vars(errors).items() if k.startswith("EXIT_")}
    assert documented == codes
    order = re.search(r"in the order\s+([0-9 <]+)", section).group(1)
    ranks = [int(c) for c in order.split("<")]
    assert ranks == errors._SEVERITY


def test_thresholds_warns_on_a_labelled_free_log(fitted, tmp_path):
    from ursafe.experiment.log import write_log

    lab = np.zeros(600, dtype=np.uint8)
    lab[200:260] = 1
    write_log(tmp_path / "labelled.h5", small_log(600, collision=lab))
    r = run("thresholds", fitted / "model.json", tmp_path / "labelled.h5", "--observer",
            "momentum", "-o", tmp_path / "th.json")  # fmt: skip
    assert r.exit_code == 0, r.output
    warn = [ln for ln in r.output.splitlines() if ln.startswith("warning:")]
    assert any("labelled.h5" in w and "collision labels are set" in w for w in warn), r.output
