"""Excitation trajectories: Eq. (4) family, limit checker, file format, .mat import,
URScript export and the CLI (the optimiser is in test_optimize.py)."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
import scipy.io
from click.testing import CliRunner

from ursafe.cli.main import main as cli
from ursafe.config import load_config
from ursafe.errors import InputError
from ursafe.trajectory import (
    Limits,
    Trajectory,
    check_trajectory,
    import_mat,
    load_trajectory,
    save_trajectory,
)
from ursafe.trajectory.fourier import basis, midpoint_grid, time_grid
from ursafe.trajectory.urscript import to_urscript

PAPER_COND = 93.27
PAPER_MAT = "trajectories/ptrnSrch_N12T30QR.mat"


@pytest.fixture(scope="module")
def limits() -> Limits:
    return Limits.from_mapping(load_config()["trajectory"])


@pytest.fixture(scope="module")
def q0() -> np.ndarray:
    return np.array(load_config()["trajectory"]["q0"])


def random_traj(rng, n=7, period=20.0, q0=None, scale=0.2) -> Trajectory:
    q0 = np.zeros(6) if q0 is None else q0
    return Trajectory(
        scale * rng.standard_normal((6, n)), scale * rng.standard_normal((6, n)), q0, period
    )


def fit_into(traj: Trajectory, limits: Limits, fill: float) -> Trajectory:
    """The same trajectory scaled so that its tightest limit is used to ``fill``."""
    rep = check_trajectory(traj, limits)
    q0 = traj.q0
    r = max(
        np.max(rep.qd_ratio),
        np.max(rep.qdd_ratio),
        np.max((rep.q_hi - q0) / (limits.q_max - q0)),
        np.max((q0 - rep.q_lo) / (q0 - limits.q_min)),
    )
    return Trajectory.from_vector(traj.vector * fill / r, q0, traj.period)


# ---------------------------------------------------------------- Eq. (4)
@pytest.mark.parametrize("n,period", [(1, 2.0), (5, 10.0), (12, 30.0), (15, 50.0)])
def test_boundary_conditions_1e_10(rng, n, period):
    q0 = rng.uniform(-1, 1, 6)
    traj = random_traj(rng, n, period, q0, scale=1.0)
    for t_end in (0.0, period):
        q, qd, qdd = traj.evaluate(t_end, wrap=False)  # the formula itself at t = T
        assert np.max(np.abs(q[0] - q0)) < 1e-10
        assert np.max(np.abs(qd[0])) < 1e-10
        assert np.max(np.abs(qdd[0])) < 1e-10
    # c_pol (seconds, lowest power first) reproduces the same quintic
    t = np.linspace(0, period, 11)
    poly = np.vander(t, 6, increasing=True) @ traj.c_pol.T
    four = traj.evaluate(t, wrap=False)[0] - poly
    assert np.allclose(four[0] + poly[-1], q0, atol=1e-10)


def test_analytic_derivatives_match_finite_differences(rng):
    traj = random_traj(rng, 9, 17.0, rng.uniform(-1, 1, 6), scale=0.5)
    t = rng.uniform(0.1, 16.9, 40)
    h = 1e-5
    for order in (1, 2, 3, 4):
        fd = (traj.derivative(t + h, order - 1) - traj.derivative(t - h, order - 1)) / (2 * h)
        an = traj.derivative(t, order)
        assert np.max(np.abs(fd - an)) <= 1e-7 * max(1.0, np.max(np.abs(an)))


def test_periodic_and_continuous_across_the_period(rng):
    traj = random_traj(rng, 6, 12.0, rng.uniform(-1, 1, 6))
    for order in (0, 1, 2):
        before = traj.derivative(12.0 - 1e-9, order)
        after = traj.derivative(12.0 + 1e-9, order)
        assert np.allclose(before, after, atol=1e-6)
        assert np.allclose(traj.derivative(3.3, order), traj.derivative(3.3 + 24.0, order))


@pytest.mark.parametrize("factor", [1.0, 2.5, 3.0])
def test_slowed_is_the_same_path_in_time_scaled(rng, factor):
    """q_s(t) = q(t / k): velocities / k, accelerations / k^2 (closed form of Eq. 4)."""
    traj = random_traj(rng, 5, 10.0, rng.uniform(-1, 1, 6), scale=0.5)
    slow = traj.slowed(factor)
    assert slow.period == pytest.approx(factor * traj.period)
    t = rng.uniform(0, slow.period, 50)
    q, qd, qdd = traj.evaluate(t / factor)
    qs, qds, qdds = slow.evaluate(t)
    assert np.allclose(qs, q, atol=1e-10)
    assert np.allclose(qds, qd / factor, atol=1e-10)
    assert np.allclose(qdds, qdd / factor**2, atol=1e-10)
    limits = Limits(np.full(6, -50.0), np.full(6, 50.0), np.full(6, 10.0), np.full(6, 100.0))
    fast, slowed = check_trajectory(traj, limits), check_trajectory(slow, limits)
    assert np.max(slowed.qd_ratio) <= np.max(fast.qd_ratio) + 1e-12
    assert np.max(slowed.qdd_ratio) <= np.max(fast.qdd_ratio) + 1e-12
    with pytest.raises(InputError, match=">= 1"):
        traj.slowed(0.5)


def test_evaluate_shapes_and_sample(rng):
    traj = random_traj(rng, 4, 10.0)
    q, qd, qdd = traj.evaluate(1.5)
    assert q.shape == qd.shape == qdd.shape == (1, 6)
    s = traj.sample(100.0)
    assert s.t.shape == (1001,) and s.q.shape == (1001, 6)
    assert s.t[0] == 0 and s.t[-1] == pytest.approx(10.0)
    assert traj.harmonics == 4 and traj.period == 10.0 and traj.wf == pytest.approx(2 * np.pi / 10)
    assert traj.a.shape == traj.b.shape == (6, 4) and traj.q0.shape == (6,)
    with pytest.raises(InputError):
        traj.sample(0.0)


def test_basis_is_linear_in_the_coefficients(rng):
    traj = random_traj(rng, 5, 8.0, rng.uniform(-1, 1, 6))
    t = np.linspace(0, 8, 33)
    x = np.hstack([traj.a, traj.b])
    for m in range(3):
        h = basis(t, 5, 8.0, m)
        ref = traj.derivative(t, m)
        assert np.allclose(h @ x.T + (traj.q0 if m == 0 else 0), ref, atol=1e-12)


def test_bad_coefficients_raise():
    with pytest.raises(InputError):
        Trajectory(np.zeros((5, 3)), np.zeros((5, 3)), np.zeros(6), 10.0)
    with pytest.raises(InputError):
        Trajectory(np.zeros((6, 3)), np.zeros((6, 2)), np.zeros(6), 10.0)
    with pytest.raises(InputError):
        Trajectory(np.zeros((6, 3)), np.zeros((6, 3)), np.zeros(6), -1.0)
    with pytest.raises(InputError):
        Trajectory(np.full((6, 3), np.nan), np.zeros((6, 3)), np.zeros(6), 10.0)


def test_grids():
    g = time_grid(30.0, 0.1)
    assert g[0] == 0 and g[-1] == 30.0 and np.allclose(np.diff(g), 0.1)
    m = midpoint_grid(30.0, 0.1)
    assert m.size == 300 and m[0] == pytest.approx(0.05) and m[-1] == pytest.approx(29.95)


# ---------------------------------------------------------------- limits
def test_checker_reports_true_maxima(rng, limits, q0):
    traj = fit_into(random_traj(rng, 12, 30.0, q0), limits, 0.9)
    rep = check_trajectory(traj, limits)
    t = np.linspace(0, 30, 600001)  # 5e-5 s brute force
    q, qd, qdd = traj.evaluate(t)
    assert np.allclose(rep.max_qd, np.abs(qd).max(0), rtol=1e-8)
    assert np.allclose(rep.max_qdd, np.abs(qdd).max(0), rtol=1e-8)
    assert np.allclose(rep.q_hi, q.max(0), atol=1e-9)
    assert np.allclose(rep.q_lo, q.min(0), atol=1e-9)
    assert rep.within_limits and rep.violations() == []


def test_checker_catches_violations(rng, limits, q0):
    base = fit_into(random_traj(rng, 8, 20.0, q0), limits, 1.0)
    assert check_trajectory(base, limits).within_limits
    over = Trajectory.from_vector(base.vector * 1.02, q0, 20.0)
    rep = check_trajectory(over, limits)
    assert not rep.within_limits
    assert rep.violations()
    # a violation that lives only between the points of a coarse (0.5 s) check grid
    n, period = 12, 30.0
    x = np.zeros((6, 2 * n))
    x[3, n - 1] = 1.0  # b_{4,12}: qdd4 peaks of ~ w_f * 12 between grid points
    traj = Trajectory.from_vector(x.reshape(-1), q0, period)
    coarse = np.abs(traj.evaluate(np.arange(0, period + 1e-9, 0.5))[2][:, 3]).max()
    true = check_trajectory(traj, limits).max_qdd[3]
    scale = 1.01 / true  # 1 % over the limit at the true maximum
    traj = Trajectory.from_vector(x.reshape(-1) * scale, q0, period)
    rep = check_trajectory(traj, limits)
    assert coarse * scale < 1.0 < rep.max_qdd[3]
    assert not rep.within_limits
    assert any("qdd4" in v for v in rep.violations())


def test_checker_catches_position_violation(q0, limits):
    x = np.zeros((6, 2))
    x[1, 1] = 3.0  # b_{2,1}: joint 2 swings far beyond q_max = 0
    traj = Trajectory.from_vector(x.reshape(-1), q0, 10.0)
    rep = check_trajectory(traj, limits)
    assert rep.q_excess[1] > 0 and not rep.within_limits
    assert any(v.startswith("q2 ") for v in rep.violations())


def test_limits_that_cannot_hold(limits, q0):
    d = limits.to_dict()
    bad = dict(d, q_min=[0.0] * 6, q_max=[0.0] * 6)
    with pytest.raises(InputError, match="q_min >= q_max"):
        Limits.from_mapping(bad)
    with pytest.raises(InputError, match="qd_max"):
        Limits.from_mapping(dict(d, qd_max=[1, 1, 0, 1, 1, 1]))
    with pytest.raises(InputError, match="missing"):
        Limits.from_mapping({"q_min": d["q_min"]})
    with pytest.raises(InputError, match="6 entries"):
        Limits.from_mapping(dict(d, q_max=[1.0, 2.0]))
    q_out = q0.copy()
    q_out[1] = 0.5  # above q_max[1] = 0
    with pytest.raises(InputError, match="q0 of joint 2"):
        limits.validate(q0=q_out)


# ---------------------------------------------------------------- file format
def test_json_roundtrip_is_exact(tmp_path, rng, limits, q0):
    traj = random_traj(rng, 5, 10.0, q0).with_meta(limits=limits, cond=12.5, seed=3)
    p = save_trajectory(tmp_path / "t.json", traj)
    back = load_trajectory(p)
    assert np.array_equal(back.a, traj.a) and np.array_equal(back.b, traj.b)
    assert np.array_equal(back.q0, traj.q0) and back.period == traj.period
    assert back.meta["limits"] == limits and back.meta["seed"] == 3
    data = json.loads(p.read_text())
    for key in ("harmonics", "period", "wf", "q0", "a", "b", "c_pol", "limits", "objective",
                "cond", "seed", "provenance"):  # fmt: skip
        assert key in data


def _write(tmp_path, data, name="bad.json"):
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    return p


def test_corrupted_or_incomplete_files_raise(tmp_path, rng, q0):
    good = json.loads(
        save_trajectory(tmp_path / "g.json", random_traj(rng, 3, 6.0, q0)).read_text()
    )
    text = json.dumps(good)
    cases = {
        "truncated": text[: len(text) // 2],
        "not an object": "[1, 2, 3]",
        "wrong format": dict(good, format="other"),
        "missing a": {k: v for k, v in good.items() if k != "a"},
        "wrong shape": dict(good, b=good["b"][:5]),
        "bad harmonics": dict(good, harmonics=0),
        "nan": text.replace(str(good["a"][0][0]), "NaN", 1),
        "wf mismatch": dict(good, wf=good["wf"] * 1.1),
        "tampered a": dict(good, a=[[v + 1e-3 for v in row] for row in good["a"]]),
    }
    for name, data in cases.items():
        p = _write(tmp_path, data, f"{name.replace(' ', '_')}.json")
        with pytest.raises(InputError) as exc:
            load_trajectory(p)
        assert str(p) in str(exc.value), name
    with pytest.raises(InputError, match="not found"):
        load_trajectory(tmp_path / "missing.json")


# ---------------------------------------------------------------- .mat import
def test_import_paper_trajectory(real_data, limits):
    traj = import_mat(real_data / PAPER_MAT)
    assert traj.harmonics == 12 and traj.period == 30.0
    prov = traj.meta["provenance"]
    assert prov["c_pol_order"] == "lowest power first"
    m = scipy.io.loadmat(real_data / PAPER_MAT, squeeze_me=True, struct_as_record=False)
    assert np.max(np.abs(traj.c_pol - m["c_pol"])) < 1e-12
    assert traj.meta["limits"] == limits
    q, qd, qdd = traj.evaluate([0.0, 30.0], wrap=False)
    assert np.allclose(q, traj.q0, atol=1e-10) and np.allclose(qd, 0, atol=1e-10)
    # the paper's trajectory breaks its own limits between its 0.5 s check points
    rep = check_trajectory(traj, limits)
    assert not rep.within_limits
    assert rep.qdd_ratio[3] == pytest.approx(1.097, abs=2e-3)
    assert rep.qdd_ratio[1] == pytest.approx(1.038, abs=2e-3)
    assert rep.q_excess[1] == pytest.approx(0.020, abs=1e-3)
    coarse = traj.evaluate(np.arange(0, 30.001, 0.5))[2]
    assert np.all(np.abs(coarse) <= limits.qdd_max * 1.0001)


def test_import_detects_power_order(tmp_path, real_data):
    m = scipy.io.loadmat(real_data / PAPER_MAT, squeeze_me=False, struct_as_record=False)
    ref = import_mat(real_data / PAPER_MAT)
    rev = tmp_path / "reversed.mat"
    scipy.io.savemat(rev, {"a": m["a"], "b": m["b"], "c_pol": m["c_pol"][:, ::-1],
                           "traj_par": m["traj_par"][0, 0]})  # fmt: skip
    traj = import_mat(rev)
    assert traj.meta["provenance"]["c_pol_order"] == "highest power first"
    assert np.array_equal(traj.vector, ref.vector)
    garbage = tmp_path / "garbage.mat"
    scipy.io.savemat(garbage, {"a": m["a"], "b": m["b"], "c_pol": m["c_pol"] + 0.1,
                               "traj_par": m["traj_par"][0, 0]})  # fmt: skip
    with pytest.raises(InputError, match="neither power order"):
        import_mat(garbage)


def test_import_bad_mat_files(tmp_path):
    p = tmp_path / "nofields.mat"
    scipy.io.savemat(p, {"x": np.zeros(3)})
    with pytest.raises(InputError, match=r"nofields\.mat.*missing a, b, c_pol, traj_par"):
        import_mat(p)
    junk = tmp_path / "junk.mat"
    junk.write_bytes(b"not a mat file at all" * 10)
    with pytest.raises(InputError, match="junk.mat"):
        import_mat(junk)
    with pytest.raises(InputError, match="not found"):
        import_mat(tmp_path / "absent.mat")


# ---------------------------------------------------------------- URScript
def _urscript_to_python(script: str) -> str:
    """Translate the URScript subset the exporter writes into Python."""
    out, depth = [], 0
    for raw in script.splitlines():
        line = (
            raw.split("#", 1)[0].strip() if not raw.strip().startswith("textmsg") else raw.strip()
        )
        if not line:
            continue
        if line == "end":
            depth -= 1
            continue
        if line.startswith(("elif", "else")):
            depth -= 1
        if line.startswith("local "):
            line = line[len("local ") :]
        out.append("    " * depth + line)
        if line.endswith(":"):
            depth += 1
    assert depth == 0
    return "\n".join(out)


def _run_urscript(script: str, q_actual=None):
    calls: dict[str, list] = {"movej": [], "speedj": [], "stopj": []}
    ns = {
        "sin": math.sin, "cos": math.cos, "floor": math.floor,
        "movej": lambda q, a, v: calls["movej"].append((list(q), len(calls["speedj"]))),
        "speedj": lambda qd, a, t: calls["speedj"].append((list(qd), a, t)),
        "stopj": lambda a: calls["stopj"].append(a),
        "textmsg": lambda *a: None,
        "get_actual_joint_positions": lambda: list(q_actual(len(calls["speedj"]))),
    }  # fmt: skip
    exec(compile(_urscript_to_python(script), "<urscript>", "exec"), ns)  # noqa: S102
    return calls


def _array(script: str, name: str) -> np.ndarray:
    m = re.search(rf"^\s*local {name} = \[([^\]]*)\]", script, re.M)
    assert m, name
    return np.array([float(v) for v in m.group(1).split(",")])


def test_urscript_coefficients_and_header(rng, limits, q0):
    traj = fit_into(random_traj(rng, 5, 10.0, q0), limits, 0.9).with_meta(limits=limits)
    script = to_urscript(traj)
    assert np.array_equal(_array(script, "a").reshape(6, 5), traj.a)
    assert np.array_equal(_array(script, "b").reshape(6, 5), traj.b)
    assert np.array_equal(_array(script, "c").reshape(6, 6), traj.c_pol)
    assert np.array_equal(_array(script, "q0"), traj.q0)
    assert float(re.search(r"local wf = (\S+)", script).group(1)) == traj.wf
    assert float(re.search(r"local dt = (\S+)", script).group(1)) == 0.002
    header = script.split("def ")[0]
    for word in ("qd_max", "qdd_max", "q_min", "q_max", "SAFETY", "within limits: yes", "speedj"):
        assert word in header
    assert script.index("movej(q0") < script.index("speedj(qd")


def test_urscript_program_reproduces_the_velocity(rng, limits, q0):
    traj = fit_into(random_traj(rng, 4, 6.0, q0), limits, 0.9).with_meta(limits=limits)
    calls = _run_urscript(to_urscript(traj, cycles=2))
    assert calls["movej"] == [(traj.q0.tolist(), 0)]  # movej to q0 before any speedj
    cmd = np.array([c[0] for c in calls["speedj"]])
    assert cmd.shape == (6000, 6)  # 2 periods at 500 Hz
    assert {c[2] for c in calls["speedj"]} == {0.002}
    t = np.arange(6000) * 0.002
    assert np.max(np.abs(cmd - traj.evaluate(t)[1])) < 1e-10
    assert len(calls["stopj"]) == 1


def test_urscript_position_feedback(rng, limits, q0):
    traj = fit_into(random_traj(rng, 3, 4.0, q0), limits, 0.9).with_meta(limits=limits)
    offset = np.array([0.01, -0.02, 0.0, 0.03, 0.0, -0.01])

    def q_actual(i):
        return traj.evaluate(i * 0.002)[0][0] + offset

    calls = _run_urscript(to_urscript(traj, kp=2.0), q_actual)
    cmd = np.array([c[0] for c in calls["speedj"]])
    ref = traj.evaluate(np.arange(cmd.shape[0]) * 0.002)[1]
    assert np.max(np.abs(cmd - (ref - 2.0 * offset))) < 1e-9


def test_urscript_bad_options(rng):
    traj = random_traj(rng, 3, 4.0)
    for kw in ({"cycles": 0}, {"dt": 0.0}, {"kp": -1.0}, {"name": "1bad"}):
        with pytest.raises(InputError):
            to_urscript(traj, **kw)


# ---------------------------------------------------------------- plot
def test_plot_writes_png(tmp_path, rng, limits, q0):
    from ursafe.trajectory.plot import plot_trajectory

    traj = fit_into(random_traj(rng, 3, 5.0, q0), limits, 0.8)
    out = plot_trajectory(traj, tmp_path / "p.png", limits, cond=42.0)
    assert out.read_bytes()[:4] == b"\x89PNG"


# ---------------------------------------------------------------- CLI
def test_cli_import_show_export(tmp_path, real_data):
    runner = CliRunner()
    out = tmp_path / "paper.json"
    res = runner.invoke(cli, ["trajectory", "import", str(real_data / PAPER_MAT), "-o", str(out)])
    assert res.exit_code == 0, res.output
    data = json.loads(out.read_text())
    cond = data["cond"]
    print(f"\npaper N=12 T=30 trajectory: cond(W_b) with our base regressor = {cond:.2f} "
          f"(0.1 s grid), {data['provenance']['cond_paper_grid']:.2f} on the paper's 0.5 s "
          f"grid; the paper reports {PAPER_COND}")  # fmt: skip
    assert 30 < cond < 500
    res = runner.invoke(cli, ["trajectory", "show", str(out), "--json"])
    assert res.exit_code == 0, res.output
    shown = json.loads(res.stdout)
    assert set(shown) == {"cond", "max_qd_ratio", "max_qdd_ratio", "within_limits"}
    assert shown["cond"] == pytest.approx(cond, rel=1e-9)
    assert len(shown["max_qd_ratio"]) == 6 and len(shown["max_qdd_ratio"]) == 6
    assert shown["within_limits"] is False
    assert shown["max_qdd_ratio"][3] == pytest.approx(1.097, abs=2e-3)
    png = tmp_path / "paper.png"
    res = runner.invoke(cli, ["trajectory", "show", str(out), "--plot", str(png)])
    assert res.exit_code == 0 and png.exists()
    assert "within limits: NO" in res.stdout
    script = tmp_path / "paper.script"
    res = runner.invoke(cli, ["trajectory", "export", str(out), "--urscript", "-o", str(script)])
    assert res.exit_code == 0, res.output
    assert np.array_equal(_array(script.read_text(), "a").reshape(6, 12), np.array(data["a"]))
    assert "VIOLATION" in script.read_text()


def test_cli_bad_input_is_one_line_exit_1(tmp_path, rng, q0):
    runner = CliRunner()
    bad = tmp_path / "broken.json"
    bad.write_text('{"format": "ursafe-trajectory", "version": 1, "harmonics": 3')
    for args in (
        ["trajectory", "show", str(bad), "--json"],
        ["trajectory", "export", str(bad), "--urscript", "-o", str(tmp_path / "x.script")],
    ):
        res = runner.invoke(cli, args)
        assert res.exit_code == 4
        assert res.stderr.count("\n") == 1 and "broken.json" in res.stderr
        assert res.stdout == ""
    assert not (tmp_path / "x.script").exists()
    mat = tmp_path / "empty.mat"
    scipy.io.savemat(mat, {"x": 1.0})
    res = runner.invoke(cli, ["trajectory", "import", str(mat), "-o", str(tmp_path / "y.json")])
    assert res.exit_code == 4 and "empty.mat" in res.stderr and "missing" in res.stderr
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[trajectory]\nq0 = [0.0, 0.5, 0.0, -1.5, 0.0, 0.0]\n")
    res = runner.invoke(
        cli, ["trajectory", "optimize", "-N", "2", "-T", "4", "-c", str(cfg), "-o",
              str(tmp_path / "z.json")],
    )  # fmt: skip
    assert res.exit_code == 4 and "q0 of joint 2" in res.stderr
    assert res.stderr.count("\n") == 1
    cfg.write_text("[trajectory]\nq_min = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n")
    res = runner.invoke(
        cli, ["trajectory", "optimize", "-c", str(cfg), "-o", str(tmp_path / "z.json")]
    )
    assert res.exit_code == 4 and "q_min >= q_max" in res.stderr
    assert not (tmp_path / "z.json").exists()
