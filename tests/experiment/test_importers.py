"""Importers of real UR10e CSV logs (headerless 31/25/19 columns, RTDE header)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.cli.main import main
from ursafe.errors import InputError
from ursafe.experiment import importers as imp
from ursafe.experiment.importers import import_csv
from ursafe.experiment.log import read_log, write_log


def row(t: float, n: int = 31, base: float = 0.1, fmt: str = "{:.6f}") -> str:
    vals = [t] + [base + 0.001 * k for k in range(n - 1)]
    return ",".join(fmt.format(v) for v in vals)


def write_lines(path: Path, lines: list[str], end: str = "\n") -> Path:
    path.write_text("\n".join(lines) + end)
    return path


# --------------------------------------------------------------------------- real logs


@pytest.mark.real
def test_import_every_real_log(real_data: Path, tmp_path: Path) -> None:
    files = sorted(real_data.glob("*/*.csv"))
    assert len(files) >= 30
    lines = []
    for f in files:
        log, rep = import_csv(f)
        n_lines = f.read_text().count("\n") + (0 if f.read_text().endswith("\n") else 1)
        assert rep.total_rows == n_lines, f
        assert rep.kept_rows + rep.bad_rows == rep.total_rows, f
        assert sum(rep.reasons.values()) == rep.bad_rows
        assert rep.kept_rows == log.n_samples >= 0.95 * rep.total_rows, f
        assert np.all(np.diff(log.t) > 0), f
        assert log.t[0] > 0  # controller time base, not shifted to 0
        assert 0.009 <= rep.median_dt <= 0.011  # ~100 Hz
        if f.name.startswith("collision_"):
            assert rep.format == "ur10e-25" and log.extras["extra"].shape == (log.n_samples, 6)
            assert log.current_target is None
        else:
            assert rep.format == "ur10e-31" and log.current_target.shape == (log.n_samples, 6)
            assert log.torque_target.shape == (log.n_samples, 6)
        assert np.abs(log.q).max() < 2 * np.pi + 0.1
        lines.append(f"{f.name}: {rep.total_rows} rows, {rep.bad_rows} bad {rep.reasons}")
    # one real log through the writer and reader
    out = tmp_path / "run.h5"
    log, _ = import_csv(real_data / "collision" / "collision_wrist.csv", payload_mass=0.0)
    write_log(out, log)
    back = read_log(out)
    np.testing.assert_array_equal(back.extras["extra"], log.extras["extra"])
    print("\n".join(lines))


@pytest.mark.real
def test_real_identification_log_values(real_data: Path) -> None:
    f = real_data / "identification" / "ur-20_02_10-30sec_12harm.csv"
    log, rep = import_csv(f, payload_mass=0.0)
    first = [float(x) for x in f.read_text().split("\n", 1)[0].split(",")]
    assert log.t[0] == first[0] == 1017.78
    np.testing.assert_array_equal(log.q[0], first[1:7])
    np.testing.assert_array_equal(log.current[0], first[13:19])
    np.testing.assert_array_equal(log.torque_target[0], first[25:31])
    assert rep.kept_rows == 3691


# --------------------------------------------------------------------------- dirty rows


def test_dirty_rows_skipped_counted_reported(tmp_path: Path) -> None:
    good = [row(10.0 + 0.01 * i) for i in range(20)]
    lines = list(good)
    lines[3] = good[3] + ",0.5"  # one field too many
    lines[5] = good[5].replace(",", "", 1)  # merged values -> 30 fields
    lines[7] = row(10.07).replace("0.105000", "1e154")  # absurd value
    lines[8] = row(10.08).replace("0.106000", "nan")  # non-finite
    lines[9] = ""  # blank line
    lines[11] = row(10.10)  # duplicate time stamp of line 11 (index 10)
    lines[13] = row(9.0)  # out of order
    lines[14] = row(10.14).replace("0.110000", "0.11x")  # unparseable
    lines.append(good[0][:40])  # truncated, no newline, too few fields
    path = write_lines(tmp_path / "dirty.csv", lines, end="")
    log, rep = import_csv(path)
    assert rep.format == "ur10e-31"
    assert rep.total_rows == 21
    assert rep.reasons == {
        imp.REASON_FIELDS: 2,
        imp.REASON_RANGE: 1,
        imp.REASON_NONFINITE: 1,
        imp.REASON_BLANK: 1,
        imp.REASON_DUPLICATE: 1,
        imp.REASON_ORDER: 1,
        imp.REASON_PARSE: 1,
        imp.REASON_UNTERMINATED: 1,
    }
    assert rep.bad_rows == 9 and rep.kept_rows == 12 == log.n_samples
    assert rep.examples[imp.REASON_FIELDS] == [4, 6]
    assert rep.examples[imp.REASON_RANGE] == [8]
    assert rep.examples[imp.REASON_BLANK] == [10]
    assert rep.examples[imp.REASON_DUPLICATE] == [12]
    assert rep.examples[imp.REASON_ORDER] == [14]
    assert rep.examples[imp.REASON_UNTERMINATED] == [21]
    assert np.all(np.diff(log.t) > 0)
    text = "\n".join(rep.lines())
    assert "9 skipped" in text and "1e154" not in text and "line 4, 6" in text


def test_last_line_without_newline(tmp_path: Path) -> None:
    """A complete last line without end of line is kept; a cut-off number is not."""
    lines = [row(1.0 + 0.01 * i) for i in range(5)]
    log, rep = import_csv(write_lines(tmp_path / "a.csv", lines, end=""))
    assert rep.bad_rows == 0 and log.n_samples == 5
    lines[-1] = lines[-1][:-3]  # last value 0.129000 -> 0.129
    log, rep = import_csv(write_lines(tmp_path / "b.csv", lines, end=""))
    assert rep.reasons == {imp.REASON_UNTERMINATED: 1} and log.n_samples == 4


def test_time_glitch_keeps_longest_run(tmp_path: Path) -> None:
    lines = [row(5.0 + 0.01 * i) for i in range(30)]
    lines[10] = row(900.0)  # a wild but plausible time stamp
    log, rep = import_csv(write_lines(tmp_path / "g.csv", lines))
    assert rep.reasons == {imp.REASON_ORDER: 1} and rep.examples[imp.REASON_ORDER] == [11]
    assert log.n_samples == 29


@pytest.mark.parametrize("n", [19, 25])
def test_other_layouts(tmp_path: Path, n: int) -> None:
    lines = [row(2.0 + 0.01 * i, n=n) for i in range(10)] + [row(3.0, n=31)]
    log, rep = import_csv(write_lines(tmp_path / "x.csv", lines), payload_mass=2.6)
    assert rep.format == f"ur10e-{n}" and rep.reasons == {imp.REASON_FIELDS: 1}
    assert log.current.shape == (10, 6) and log.current_target is None
    assert log.payload_mass == 2.6
    assert ("extra" in log.extras) == (n == 25)
    np.testing.assert_allclose(log.qd[0], 0.1 + 0.001 * np.arange(6, 12))


# --------------------------------------------------------------------------- RTDE


def rtde_lines(delim: str, n: int = 8, extra: bool = True) -> list[str]:
    names = ["timestamp"]
    for base in ("actual_q", "actual_qd", "actual_current", "target_current", "target_moment"):
        names += [f"{base}_{j}" for j in range(6)]
    if extra:
        names += [f"actual_TCP_pose_{j}" for j in range(6)] + ["robot_mode"]
    out = [delim.join(names)]
    for i in range(n):
        vals = [50.0 + 0.002 * i] + [0.01 * k + i for k in range(len(names) - 1)]
        out.append(delim.join(repr(v) for v in vals))
    return out


@pytest.mark.parametrize("delim", [",", " ", ";"])
def test_rtde_header(tmp_path: Path, delim: str) -> None:
    lines = rtde_lines(delim)
    lines.insert(3, "")  # blank line
    log, rep = import_csv(write_lines(tmp_path / "rtde.csv", lines))
    assert rep.format == "rtde" and rep.total_rows == 9 and rep.kept_rows == 8
    assert rep.reasons == {imp.REASON_BLANK: 1}
    np.testing.assert_allclose(log.t, 50.0 + 0.002 * np.arange(8))
    np.testing.assert_allclose(log.q[2], 2 + 0.01 * np.arange(6))
    np.testing.assert_allclose(log.torque_target[0], 0.01 * np.arange(24, 30))
    assert log.extras["rtde/actual_TCP_pose"].shape == (8, 6)
    assert log.extras["rtde/robot_mode"].shape == (8,)
    write_log(tmp_path / "rtde.h5", log)
    assert read_log(tmp_path / "rtde.h5").extras["rtde/actual_TCP_pose"].shape == (8, 6)


def test_rtde_joint_temperatures_imported_as_the_log_formats_extra(tmp_path: Path) -> None:
    """RTDE's joint_temperatures_0..5 become the joint_temperature extra (N, 6) [deg C]
    that record and monitor write, to be read beside a drift finding."""
    lines = rtde_lines(",", extra=False)
    lines[0] += "," + ",".join(f"joint_temperatures_{j}" for j in range(6))
    for i in range(1, len(lines)):
        lines[i] += "," + ",".join(str(30.0 + j + 0.1 * i) for j in range(6))
    log, _ = import_csv(write_lines(tmp_path / "temp.csv", lines))
    assert log.extras["joint_temperature"].shape == (8, 6)
    np.testing.assert_allclose(log.extras["joint_temperature"][0], 30.1 + np.arange(6))
    write_log(tmp_path / "temp.h5", log)
    assert read_log(tmp_path / "temp.h5").extras["joint_temperature"].shape == (8, 6)


def test_rtde_payload_columns_declare_the_payload(tmp_path: Path) -> None:
    """RTDE's payload, payload_cog_0..2 columns declare the log's payload (as the
    controller was set); a change within the file is a note; --payload-mass wins."""
    import json as _json

    from ursafe.model.payload import log_payload

    lines = rtde_lines(",", extra=False)
    lines[0] += ",payload," + ",".join(f"payload_cog_{j}" for j in range(3))
    for i in range(1, len(lines)):
        mass = 2.5 if i < 6 else 3.0
        lines[i] += f",{mass},0.01,0.02,0.05"
    log, rep = import_csv(write_lines(tmp_path / "pay.csv", lines))
    assert log.payload_mass == 2.5
    assert _json.loads(log.attrs["payload_com"]) == [0.01, 0.02, 0.05]
    assert log_payload(log).mass == 2.5
    assert any("changes within the file" in n for n in rep.notes)
    log2, _ = import_csv(write_lines(tmp_path / "pay2.csv", lines), payload_mass=1.0)
    assert log2.payload_mass == 1.0 and "payload_com" not in log2.attrs


def test_rtde_minimal_and_column_order(tmp_path: Path) -> None:
    names = [f"actual_current_{j}" for j in range(6)] + ["timestamp"]
    names += [f"actual_qd_{j}" for j in range(6)] + [f"actual_q_{j}" for j in range(6)]
    lines = [",".join(names)]
    for i in range(4):
        lines.append(",".join(str(0.25 * k + i) for k in range(len(names))))
    log, rep = import_csv(write_lines(tmp_path / "r.csv", lines))
    np.testing.assert_array_equal(log.t, [1.5, 2.5, 3.5, 4.5])
    np.testing.assert_array_equal(log.current[0], 0.25 * np.arange(6.0))
    np.testing.assert_array_equal(log.q[0], 0.25 * np.arange(13.0, 19.0))
    np.testing.assert_array_equal(log.qd[1], 1 + 0.25 * np.arange(7.0, 13.0))
    assert log.current_target is None and log.torque_target is None


def test_rtde_missing_fields(tmp_path: Path) -> None:
    lines = rtde_lines(",")
    lines[0] = lines[0].replace("actual_qd_3", "something")
    with pytest.raises(InputError, match="lacks actual_qd_3"):
        import_csv(write_lines(tmp_path / "r.csv", lines))
    lines = ["time_x,actual_q_0", "1,2"]
    with pytest.raises(InputError, match="no 'timestamp'"):
        import_csv(write_lines(tmp_path / "r.csv", lines))


# --------------------------------------------------------------------------- errors


def test_import_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not found"):
        import_csv(tmp_path / "absent.csv")
    with pytest.raises(InputError, match="empty CSV"):
        import_csv(write_lines(tmp_path / "e.csv", ["", ""]))
    with pytest.raises(InputError, match="expected\\s+31, 25 or 19"):
        import_csv(write_lines(tmp_path / "w.csv", [row(1.0 + i, n=12) for i in range(4)]))
    (tmp_path / "bin.csv").write_bytes(b"\x89HDF\r\n\x1a\n\x00\x00\x00")
    with pytest.raises(InputError, match="binary"):
        import_csv(tmp_path / "bin.csv")
    bad = [row(1.0).replace("0.101000", "1e200")]
    with pytest.raises(InputError, match="no usable rows"):
        import_csv(write_lines(tmp_path / "b.csv", bad))
    with pytest.raises(InputError, match="payload"):
        import_csv(write_lines(tmp_path / "ok.csv", [row(1.0)]), payload_mass=-1)


# --------------------------------------------------------------------------- CLI


def test_cli_import(tmp_path: Path) -> None:
    lines = [row(10.0 + 0.01 * i) for i in range(20)] + ["1,2,3"]
    src = write_lines(tmp_path / "in.csv", lines)
    out = tmp_path / "sub" / "run.h5"
    res = CliRunner().invoke(main, ["import", str(src), "-o", str(out), "--payload-mass", "2.805"])
    assert res.exit_code == 0, res.output
    assert "21 total, 20 kept, 1 skipped" in res.output
    assert "wrong number of fields (line 21)" in res.output
    log = read_log(out)
    assert log.payload_mass == 2.805 and log.n_samples == 20
    res = CliRunner().invoke(main, ["import", str(src), "-o", str(out), "--json"])
    assert res.exit_code == 0 and '"bad_rows": 1' in res.output


def test_cli_import_error_one_line(tmp_path: Path) -> None:
    src = write_lines(tmp_path / "in.csv", [row(1.0, n=7)])
    out = tmp_path / "run.h5"
    res = CliRunner().invoke(main, ["import", str(src), "-o", str(out)])
    assert res.exit_code == 4
    assert res.output.startswith("error: ") and res.output.count("\n") == 1
    assert "Traceback" not in res.output and not out.exists()


def test_row_windows_count_csv_lines_dirty_ones_included(tmp_path) -> None:
    """[identify.rows] on a CSV: lines of the file (as the paper's authors counted)."""
    from ursafe.experiment.importers import csv_row_times
    from ursafe.workflows.common import identify_row_window

    lines = [row(1.0 + 0.01 * i) for i in range(20)]
    lines[2] = "1.02,garbage"  # a dirty line: skipped by the importer
    p = tmp_path / "log.csv"
    p.write_text("\n".join(lines) + "\n")
    log, rep = import_csv(p)
    assert rep.bad_rows == 1 and log.n_samples == 19
    assert csv_row_times(p, (5, 10)) == (1.04, 1.09)
    cut = identify_row_window(log, Path(p), [5, 10], "identification")
    np.testing.assert_allclose(cut.t, 1.0 + 0.01 * np.arange(4, 10))  # lines 5..10
    with pytest.raises(InputError, match="fewer than 99 rows"):
        identify_row_window(log, Path(p), [5, 99], "identification")
    with pytest.raises(InputError, match=r"\[identify.rows\] identification"):
        identify_row_window(log, Path(p), [7, 3], "identification")


def test_row_windows_of_a_csv_with_a_header_are_samples(tmp_path) -> None:
    from ursafe.experiment.importers import csv_has_header
    from ursafe.workflows.common import identify_row_window

    names = ["timestamp"] + [f"actual_{k}_{j}" for k in ("q", "qd", "current") for j in range(6)]
    lines = [" ".join(names)] + [
        " ".join(f"{v:.4f}" for v in [0.5 + 0.01 * i] + [0.1] * 18) for i in range(12)
    ]
    p = write_lines(tmp_path / "rtde.csv", lines)
    log, _ = import_csv(p)
    assert csv_has_header(p) and log.n_samples == 12
    cut = identify_row_window(log, p, [3, 7], "validation")
    np.testing.assert_allclose(cut.t, log.t[2:7])
