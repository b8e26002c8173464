"""The ursafe-log/1 reader/writer: round trip, validation errors, atomic writes."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from ursafe.errors import InputError
from ursafe.experiment import log as logmod
from ursafe.experiment.log import SCHEMA, Log, read_log, validate_log, write_log


def make_log(n: int = 50, full: bool = True, seed: int = 0) -> Log:
    rng = np.random.default_rng(seed)
    t = 100.0 + 0.002 * np.arange(n)
    kw: dict = {}
    if full:
        kw = dict(
            current_target=rng.normal(size=(n, 6)),
            torque_target=rng.normal(size=(n, 6)),
            torque=rng.normal(size=(n, 6)),
            tau_ext=rng.normal(size=(n, 6)),
            collision=(rng.random(n) > 0.8).astype(np.uint8),
            extras={
                "qdd": rng.normal(size=(n, 6)),
                "extra": rng.normal(size=(n, 3)),
                "filtered/current": rng.normal(size=(n, 6)),
            },
            attrs={"processed": json.dumps({"cutoff": 5.0}), "count": 3, "flag": True},
        )
    return Log(
        t=t,
        q=rng.normal(size=(n, 6)),
        qd=rng.normal(size=(n, 6)),
        current=rng.normal(size=(n, 6)),
        robot="ur10e",
        payload_mass=2.805,
        source="unit test",
        **kw,
    )


def assert_logs_equal(a: Log, b: Log) -> None:
    assert set(a.datasets()) == set(b.datasets())
    for name, value in a.datasets().items():
        np.testing.assert_array_equal(value, b.datasets()[name], err_msg=name)
    assert (a.robot, a.payload_mass, a.source) == (b.robot, b.payload_mass, b.source)
    assert a.attrs == b.attrs


@pytest.mark.parametrize("full", [True, False])
def test_round_trip(tmp_path: Path, full: bool) -> None:
    log = make_log(full=full)
    path = tmp_path / "run.h5"
    write_log(path, log)
    back = read_log(path)
    assert_logs_equal(log, back)
    assert back.collision is None or back.collision.dtype == np.uint8
    assert back.t.dtype == np.float64
    assert back.n_samples == 50
    # only the target remains in the folder: no temporary files
    assert [p.name for p in tmp_path.iterdir()] == ["run.h5"]
    with h5py.File(path) as f:
        assert f.attrs["schema"] == SCHEMA
        assert not full or "current" in f["filtered"]


def test_overwrite_replaces(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    write_log(path, make_log(n=10))
    write_log(path, make_log(n=20, full=False))
    back = read_log(path)
    assert back.n_samples == 20 and back.tau_ext is None


def test_foreign_file_minimal_attrs(tmp_path: Path) -> None:
    """A file from another tool with only the schema attribute is read as it is."""
    path = tmp_path / "other.h5"
    n = 7
    with h5py.File(path, "w") as f:
        f.attrs["schema"] = np.bytes_(SCHEMA)  # bytes, as some writers store it
        f["t"] = np.arange(n, dtype=np.float32)
        f["q"] = np.zeros((n, 6), dtype=np.float32)
        f["qd"] = np.zeros((n, 6))
        f["current"] = np.zeros((n, 6), dtype=np.int16)
        f["collision"] = np.zeros(n, dtype=bool)
        f["vendor/notes"] = np.arange(3)
        f.attrs["operator"] = "someone"
    log = read_log(path)
    assert log.robot == "unknown" and log.payload_mass == 0.0 and log.source == ""
    assert log.q.dtype == np.float64 and log.collision.dtype == np.uint8
    np.testing.assert_array_equal(log.extras["vendor/notes"], np.arange(3))
    assert log.attrs == {"operator": "someone"}


def _write_raw(path: Path, **overrides) -> None:
    """Write a file by hand (bypassing validation) with datasets/attrs overridden."""
    base = make_log(n=20, full=False)
    data = {"t": base.t, "q": base.q, "qd": base.qd, "current": base.current}
    attrs = {"schema": SCHEMA, "robot": "ur10e", "payload_mass": 0.0, "source": "x"}
    for k, v in overrides.items():
        if k.startswith("attr_"):
            attrs[k[5:]] = v
        else:
            data[k] = v
    with h5py.File(path, "w") as f:
        for k, v in attrs.items():
            if v is not None:
                f.attrs[k] = v
        for k, v in data.items():
            if v is not None:
                f[k] = v


def _nan_q() -> np.ndarray:
    q = np.zeros((20, 6))
    q[5, 2] = np.nan
    return q


BAD_FILES = {
    "missing dataset": (dict(current=None), "missing dataset 'current'"),
    "wrong schema": (dict(attr_schema="ursafe-log/2"), "unknown schema 'ursafe-log/2'"),
    "no schema": (dict(attr_schema=None), "no 'schema' attribute"),
    "NaN": (dict(q=_nan_q()), "'q' has non-finite values"),
    "inf time": (dict(t=np.r_[np.arange(19.0), np.inf]), "'t' has non-finite"),
    "non-monotonic t": (dict(t=np.r_[np.arange(10.0), 5.0, np.arange(11.0, 20.0)]), "strictly"),
    "duplicate t": (dict(t=np.r_[np.arange(10.0), 9.0, np.arange(11.0, 20.0)]), "strictly"),
    "wrong shape": (dict(qd=np.zeros((20, 5))), "'qd' has shape (20, 5)"),
    "wrong length": (dict(current=np.zeros((19, 6))), "'current' has shape (19, 6)"),
    "2-D t": (dict(t=np.zeros((20, 1))), "'t'"),
    "text dataset": (dict(q=np.array([b"a"] * 20)), "'q' is not numeric"),
    "collision label": (dict(collision=np.full(20, 0.5)), "integer labels"),
    "bad payload": (dict(attr_payload_mass=-1.0), "payload_mass"),
    "short reserved": (dict(qdd=np.zeros((20, 3))), "'qdd' has shape"),
}


@pytest.mark.parametrize("kind", list(BAD_FILES))
def test_bad_file_errors(tmp_path: Path, kind: str) -> None:
    overrides, message = BAD_FILES[kind]
    path = tmp_path / "bad.h5"
    _write_raw(path, **overrides)
    with pytest.raises(InputError) as exc:
        read_log(path)
    text = str(exc.value)
    assert str(path) in text, text
    assert message in text, text
    assert "\n" not in text


def test_truncated_and_not_hdf5(tmp_path: Path) -> None:
    good = tmp_path / "good.h5"
    write_log(good, make_log(n=2000))
    raw = good.read_bytes()
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(raw[: len(raw) // 2])
    text = tmp_path / "text.h5"
    text.write_text("t,q\n1,2\n")
    empty = tmp_path / "empty.h5"
    empty.write_bytes(b"")
    for p in (truncated, text, empty):
        with pytest.raises(InputError, match="not a readable HDF5 log") as exc:
            read_log(p)
        assert str(p) in str(exc.value)
    with pytest.raises(InputError, match="not found"):
        read_log(tmp_path / "absent.h5")
    with pytest.raises(InputError, match="directory"):
        read_log(tmp_path)


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(q=np.zeros((50, 7))), "'q' has shape"),
        (dict(t=np.zeros(50)), "strictly increasing"),
        (dict(current=np.full((50, 6), np.nan)), "non-finite"),
        (dict(extras={"q": np.zeros(50)}), "shadows a core dataset"),
        (dict(attrs={"schema": "x"}), "must be set as a Log field"),
        (dict(attrs={"settings": {"a": 1}}), "json.dumps"),
    ],
)
def test_invalid_write_leaves_nothing(tmp_path: Path, change: dict, message: str) -> None:
    import dataclasses

    target = tmp_path / "out.h5"
    bad = dataclasses.replace(make_log(), **change)
    with pytest.raises(InputError, match=message) as exc:
        write_log(target, bad)
    assert str(target) in str(exc.value)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("error", [RuntimeError("disk full"), KeyboardInterrupt()])
def test_failed_write_leaves_nothing(tmp_path: Path, monkeypatch, error: BaseException) -> None:
    """A crash or Ctrl-C in the middle of writing leaves neither output nor temp file."""
    target = tmp_path / "out.h5"
    write_log(target, make_log(n=5))  # an older version must survive untouched
    before = target.read_bytes()
    calls = {"n": 0}
    real = h5py.Group.create_dataset

    def failing(self, name, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise error
        return real(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    with pytest.raises(type(error)):
        write_log(target, make_log())
    monkeypatch.undo()
    assert [p.name for p in tmp_path.iterdir()] == ["out.h5"]
    assert target.read_bytes() == before
    assert read_log(target).n_samples == 5

    new = tmp_path / "new.h5"
    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    calls["n"] = 0
    with pytest.raises(type(error)):
        write_log(new, make_log())
    assert not new.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["out.h5"]


def test_select_and_validate_normalises() -> None:
    log = make_log()
    part = log.select(slice(10, 20))
    assert part.n_samples == 10 and part.extras["qdd"].shape == (10, 6)
    np.testing.assert_array_equal(part.t, log.t[10:20])
    clean = validate_log(
        Log(t=[0, 1], q=np.zeros((2, 6)), qd=np.zeros((2, 6)), current=[[1] * 6] * 2)
    )
    assert clean.current.dtype == np.float64
    assert logmod.log_summary(clean)["samples"] == 2


def test_extras_of_other_types(tmp_path: Path) -> None:
    import dataclasses

    log = dataclasses.replace(make_log(full=False), extras={"names": np.array(["a", "bé"])})
    write_log(tmp_path / "ok.h5", log)
    assert read_log(tmp_path / "ok.h5").extras["names"].tolist() == [b"a", "bé".encode()]
    bad = dataclasses.replace(log, extras={"objs": np.array([{}, 1], dtype=object)})
    with pytest.raises(InputError, match="unsupported type"):
        write_log(tmp_path / "bad.h5", bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.h5"]
