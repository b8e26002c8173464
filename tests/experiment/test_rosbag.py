"""ROS 2 bags: the test writes its own bags with rosbags' writer (sqlite3 and MCAP)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

rosbags = pytest.importorskip("rosbags")

from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from ursafe.experiment.log import Log, read_log, write_log  # noqa: E402
from ursafe.experiment.rosbag import UR_JOINT_NAMES, import_bag  # noqa: E402

STORE = get_typestore(Stores.ROS2_HUMBLE)
JS = STORE.types["sensor_msgs/msg/JointState"]
HEADER = STORE.types["std_msgs/msg/Header"]
TIME = STORE.types["builtin_interfaces/msg/Time"]
#: the UR ROS 2 driver's order (alphabetical), not the URDF's
DRIVER_ORDER = [
    "elbow_joint",
    "shoulder_lift_joint",
    "shoulder_pan_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
]


def _log(seed: int, n: int = 400) -> Log:
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    sec, nsec = 1_700_000_000 + k // 500, (k % 500) * 2_000_000
    t = sec + nsec * 1e-9  # exactly what a header stamp gives back
    log = Log(
        t=t,
        q=rng.normal(0, 1, (n, 6)),
        qd=rng.normal(0, 0.5, (n, 6)),
        current=rng.normal(0, 2, (n, 6)),
        robot="ur10e",
        source="test",
    )
    log.attrs["_stamps"] = (sec, nsec)  # the header stamps (not written to HDF5)
    return log


def _write_bag(
    path: Path,
    log: Log,
    topic: str = "/joint_states",
    names: list[str] = DRIVER_ORDER,
    effort: np.ndarray | None = None,
    plugin: StoragePlugin = StoragePlugin.SQLITE3,
    extra_topic: bool = True,
) -> Path:
    perm = [UR_JOINT_NAMES.index(nm) if nm in UR_JOINT_NAMES else 0 for nm in names]
    eff = log.current if effort is None else effort
    secs, nsecs = log.attrs["_stamps"]
    with Writer(path, version=9, storage_plugin=plugin) as w:
        c = w.add_connection(topic, JS.__msgtype__, typestore=STORE)
        if extra_topic:  # another topic the importer must ignore
            c2 = w.add_connection("/other", "std_msgs/msg/Header", typestore=STORE)
        for i in range(log.n_samples):
            sec, nsec = int(secs[i]), int(nsecs[i])
            ns = sec * 1_000_000_000 + nsec
            msg = JS(
                header=HEADER(stamp=TIME(sec=sec, nanosec=nsec), frame_id=""),
                name=list(names),
                position=np.ascontiguousarray(log.q[i, perm]),
                velocity=np.ascontiguousarray(log.qd[i, perm]),
                effort=np.ascontiguousarray(eff[i, perm]),
            )
            w.write(c, ns, STORE.serialize_cdr(msg, JS.__msgtype__))
            if extra_topic and i == 0:
                h = HEADER(stamp=TIME(sec=sec, nanosec=nsec), frame_id="x")
                w.write(c2, ns, STORE.serialize_cdr(h, "std_msgs/msg/Header"))
    return path


def _cli(args):
    from ursafe.cli.main import main

    return CliRunner().invoke(main, args)


@pytest.mark.parametrize("plugin", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_bag_imports_to_the_same_log_as_hdf5(tmp_path, plugin):
    log = _log(1)
    h5 = tmp_path / "ref.h5"
    write_log(h5, Log(t=log.t, q=log.q, qd=log.qd, current=log.current, source="test"))
    bag = _write_bag(tmp_path / "bag", log, plugin=plugin)
    out = tmp_path / "out.h5"
    r = _cli(["import", str(bag), "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert rep["samples"] == log.n_samples and rep["message_joint_order"] == DRIVER_ORDER
    a, b = read_log(h5), read_log(out)
    np.testing.assert_array_equal(b.t, a.t)  # sec + nanosec 1e-9, as the HDF5 time
    for name in ("q", "qd", "current"):
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name))
    # the single storage file works too, and load_any_log reads bags directly
    single = next(bag.glob("*.db3" if plugin == StoragePlugin.SQLITE3 else "*.mcap"))
    c, _ = import_bag(single)
    np.testing.assert_array_equal(c.q, a.q)
    from ursafe.experiment.importers import load_any_log

    d, notes = load_any_log(bag)
    np.testing.assert_array_equal(d.current, a.current) and notes


def test_effort_as_torque_and_configurable_topic(tmp_path):
    log = _log(2)
    K = np.array([10.0, 10.7, 8.46, 9.0, 9.48, 10.12])
    bag = _write_bag(tmp_path / "bag", log, topic="/ur/joint_states", effort=log.current * K)
    gains = tmp_path / "gains.json"
    gains.write_text(json.dumps({"drive_gains": K.tolist()}))
    cfg = tmp_path / "c.toml"
    cfg.write_text('[ros]\njoint_states_topic = "/ur/joint_states"\n')
    out = tmp_path / "out.h5"
    r = _cli(["import", str(bag), "-o", str(out), "-c", str(cfg), "--effort", "torque",
              "--drive-gains", str(gains)])  # fmt: skip
    assert r.exit_code == 0, r.output
    got = read_log(out)
    np.testing.assert_allclose(got.current, log.current, rtol=1e-12)
    np.testing.assert_allclose(got.torque, log.current * K, rtol=0, atol=0)
    r = _cli(["import", str(bag), "-o", str(out), "-c", str(cfg), "--effort", "torque"])
    assert r.exit_code == 4 and "drive gains" in r.output


def test_bag_errors_are_one_line(tmp_path):
    log = _log(3, n=20)
    cases = {
        "no topic": (_write_bag(tmp_path / "a", log, topic="/js"), "no /joint_states topic"),
        "missing joint": (
            _write_bag(tmp_path / "b", log, names=DRIVER_ORDER[:5]),
            "lacks joint(s) wrist_3_joint",
        ),
    }
    unknown = tmp_path / "c.bag"
    unknown.write_bytes(b"#ROSBAG V2.0\n")
    cases["ros1"] = (unknown, "unknown storage format '.bag'")
    weird = tmp_path / "d"
    _write_bag(weird, log)
    meta = (weird / "metadata.yaml").read_text()
    (weird / "metadata.yaml").write_text(meta.replace("storage_identifier: sqlite3",
                                                      "storage_identifier: parquet"))  # fmt: skip
    cases["unknown plugin"] = (weird, "cannot read the bag")
    for what, (path, text) in cases.items():
        out = tmp_path / f"{path.name}.h5"
        r = _cli(["import", str(path), "-o", str(out)])
        assert r.exit_code == 4, (what, r.output)
        lines = r.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and text in lines[0], (
            what,
            r.output,
        )
        assert not out.exists()
