"""Export a trajectory as a URScript program that runs it on a UR e-series arm.

The program does what the paper's authors did (velocity mode): it moves to ``q0``
with ``movej``, then at every controller cycle (500 Hz on the e-series) evaluates
the Fourier series + quintic velocity on the controller from the coefficients and
commands it with ``speedj``; it ends with ``stopj``. Optionally a proportional
position correction ``kp (q_ref - q_actual)`` is added to the commanded velocity
(off by default, as in the paper).

Per cycle the controller computes ``sin/cos(ω_f τ)`` once and the higher harmonics by
the angle-addition recurrence, then ``qd_i = Σ_k a_ik c_k + b_ik s_k + Σ_m m c_im τ^(m-1)``.
Coefficients are written as flat lists (joint-major, ``a[i*N + k]``).
"""

from __future__ import annotations

import math

import numpy as np

from ursafe.errors import InputError
from ursafe.trajectory.fourier import Trajectory
from ursafe.trajectory.limits import Limits, check_trajectory

#: UR e-series controller cycle [s] (500 Hz).
CYCLE_S = 0.002
#: Longest speedj cycle accepted [s].
MAX_DT = 0.1
#: Largest position-feedback gain ``kp`` [1/s] a program may contain: 10 mrad of
#: tracking error then adds 0.1 rad/s, 5 % of the UR10e base joints' 2.09 rad/s (the
#: paper runs with 0). Far below the loop's own stability bound ``kp * dt < 1``.
KP_MAX = 10.0
#: Largest step count of a program (URScript integers are 32-bit).
MAX_STEPS = 2**31 - 1


def default_hard_limits() -> Limits:
    """The UR10e's own limits (``configs/ur10e.urdf``, from UR's ``joint_limits.yaml``)
    and :data:`~ursafe.trajectory.limits.HARD_QDD_MAX`: what :func:`to_urscript` checks
    a program against when it is given no robot."""
    from ursafe.config import DEFAULT_URDF
    from ursafe.model.urdf import load_urdf
    from ursafe.trajectory.limits import HARD_QDD_MAX, robot_limits

    return robot_limits(load_urdf(DEFAULT_URDF), HARD_QDD_MAX)


def check_program(
    traj: Trajectory,
    hard: Limits,
    *,
    cycles: int,
    dt: float,
    kp: float,
    movej_speed: float,
    movej_acc: float,
    amax: float,
    sources: dict[str, str] | None = None,
    robot: str = "the robot",
) -> None:
    """Refuse a program with a value beyond the hard limits (before anything is written).

    Every number the program commands is checked: the trajectory's positions,
    velocities and accelerations (true extremes, :func:`check_trajectory`) against
    ``hard`` (the robot's position and velocity ranges, the acceleration bound); the
    speedj acceleration ``amax`` (the design limits' largest ``qdd_max``) and
    ``movej_acc`` against the acceleration bound; ``movej_speed`` against the slowest
    joint's speed limit (movej's speed is that of the leading joint, any of them);
    ``0 <= kp <= KP_MAX``; ``CYCLE_S <= dt <= MAX_DT``; the coefficients finite.
    ``sources`` names where each value came from (``{"kp": "--kp", ...}``) for the
    message.

    Raises
    ------
    InputError
        One line: the value, where it came from, the limit and its source.
    """
    src = sources or {}

    def name(key: str) -> str:
        return f"{key} ({src[key]})" if key in src else key

    def num(x: float) -> str:
        return f"{float(x):.6g}"

    qdd_hard = float(np.min(hard.qdd_max))
    qd_hard = float(np.min(hard.qd_max))
    j_slow = int(np.argmin(hard.qd_max)) + 1
    accel = f"the hard joint acceleration limit {num(qdd_hard)} rad/s^2"
    # (key, value, lower bound, lower bound allowed, upper bound, what the upper bound is)
    checks = [
        ("kp", kp, 0.0, True, KP_MAX, f"ursafe's ceiling for the position feedback, "
         f"{num(KP_MAX)} 1/s"),
        ("dt", dt, CYCLE_S, True, MAX_DT, f"the longest speedj cycle accepted, {num(MAX_DT)} s"),
        ("movej_speed", movej_speed, 0.0, False, qd_hard,
         f"{robot}'s joint speed limit {num(qd_hard)} rad/s (joint {j_slow})"),
        ("movej_acc", movej_acc, 0.0, False, qdd_hard, accel),
        ("qdd_max", amax, 0.0, False, qdd_hard, accel),
    ]  # fmt: skip
    for key, value, lo, lo_ok, hi, what in checks:
        v = float(value)
        if not math.isfinite(v):
            raise InputError(f"{name(key)} = {v} is not a finite number; no program was written")
        if v > hi * (1 + 1e-12):
            raise InputError(f"{name(key)} = {num(v)} exceeds {what}; no program was written")
        if v < lo or (v == lo and not lo_ok):
            floor = f"the controller cycle, {num(CYCLE_S)} s" if key == "dt" else f"{num(lo)}"
            raise InputError(
                f"{name(key)} = {num(v)} must be {'at least' if lo_ok else 'above'} {floor};"
                " no program was written"
            )
    if cycles < 1:
        raise InputError(f"{name('cycles')} must be >= 1, got {cycles}; no program was written")
    steps = cycles * traj.period / dt
    if not steps <= MAX_STEPS:
        raise InputError(
            f"{name('cycles')} = {cycles}: {steps:.3g} controller steps exceed URScript's"
            f" {MAX_STEPS}; no program was written"
        )
    for label, arr in (("a", traj.a), ("b", traj.b), ("c_pol", traj.c_pol), ("q0", traj.q0)):
        if not np.all(np.isfinite(np.asarray(arr, dtype=float))):
            raise InputError(f"the trajectory's {label} holds NaN or infinite values")
    if not (math.isfinite(traj.wf) and traj.wf > 0):
        raise InputError(f"the trajectory's wf = {num(traj.wf)} is not a positive number")
    rep = check_trajectory(traj, hard)
    if not rep.within_limits:
        broken = rep.violations()
        more = f" (and {len(broken) - 1} more)" if len(broken) > 1 else ""
        raise InputError(
            f"the trajectory leaves {robot}'s own limits (qdd <= {num(qdd_hard)} rad/s^2):"
            f" {broken[0]}{more}; no program was written"
        )


def _num(x: float) -> str:
    return repr(float(x))


def _flat(arr: np.ndarray) -> str:
    return "[" + ", ".join(_num(v) for v in np.asarray(arr, dtype=float).reshape(-1)) + "]"


def to_urscript(
    traj: Trajectory,
    limits: Limits | None = None,
    *,
    cycles: int = 1,
    dt: float = CYCLE_S,
    kp: float = 0.0,
    movej_speed: float = 0.3,
    movej_acc: float = 0.5,
    name: str = "ursafe_excitation",
    hard: Limits | None = None,
    sources: dict[str, str] | None = None,
    robot: str = "the UR10e",
) -> str:
    """The URScript program (text) that runs ``traj`` ``cycles`` times in velocity mode.

    Every value written into the program is checked first against the hard limits
    ``hard`` (default: :func:`default_hard_limits`, the UR10e's), see
    :func:`check_program`; a value beyond them raises and nothing is returned.
    """
    if not name.isidentifier():
        raise InputError(f"program name must be an identifier, got {name!r}")
    lim = limits if limits is not None else traj.meta.get("limits")
    amax = float(np.max(lim.qdd_max)) if lim is not None else 2.5
    named = dict(sources or {})
    if lim is not None and "qdd_max" not in named:
        named["qdd_max"] = "the largest qdd_max of the design limits, speedj's acceleration"
    check_program(
        traj,
        hard if hard is not None else default_hard_limits(),
        cycles=cycles,
        dt=dt,
        kp=kp,
        movej_speed=movej_speed,
        movej_acc=movej_acc,
        amax=amax,
        sources=named,
        robot=robot,
    )
    steps = int(round(cycles * traj.period / dt))
    lines = _header(traj, lim, cycles, dt)
    lines += _declarations(traj, name, dt, steps, kp, amax)
    lines += _motion(name, movej_speed, movej_acc)
    return "\n".join(lines) + "\n"


def _header(traj: Trajectory, lim: Limits | None, cycles: int, dt: float) -> list[str]:
    """The program's comment header: the trajectory, the limits it was checked against
    (with what it reaches) and the safety notes."""
    n = traj.harmonics
    lines: list[str] = []
    h = lines.append
    h("# ursafe excitation trajectory for a UR e-series arm (UR10e), URScript")
    h(f"# harmonics N = {n}, period T = {traj.period:g} s, wf = {float(traj.wf)!r} rad/s, "
      f"cycles = {cycles}, duration = {cycles * traj.period:g} s")  # fmt: skip
    h(f"# q0 = {_flat(traj.q0)} rad")
    cond = traj.meta.get("cond")
    if cond is not None:
        h(f"# cond(W_b) = {float(cond):.4g} (on a {traj.meta.get('cond_grid_dt', 0.1)} s grid)")
    prov = traj.meta.get("provenance") or {}
    if prov:
        src = prov.get("source") or f"ursafe {prov.get('version', '?')} {prov.get('created', '')}"
        h(f"# source: {src}")
    if lim is not None:
        rep = check_trajectory(traj, lim)
        h("# limits the trajectory was checked against (0.01 s grid, true maxima):")
        h(f"#   q_min   = {_flat(lim.q_min)} rad")
        h(f"#   q_max   = {_flat(lim.q_max)} rad")
        h(f"#   qd_max  = {_flat(lim.qd_max)} rad/s   reached {_flat(np.round(rep.max_qd, 4))}")
        h(f"#   qdd_max = {_flat(lim.qdd_max)} rad/s^2 reached {_flat(np.round(rep.max_qdd, 4))}")
        h(f"#   q reached: min {_flat(np.round(rep.q_lo, 4))}")
        h(f"#              max {_flat(np.round(rep.q_hi, 4))}")
        h(f"#   within limits: {'yes' if rep.within_limits else 'NO'}")
        for v in rep.violations():
            h(f"#   VIOLATION: {v}")
    else:
        h("# limits: none recorded in the trajectory file; NOT CHECKED")
    h("#")
    h("# SAFETY NOTES")
    h("# - Run it first in URSim, then on the real arm at a reduced speed slider, with the")
    h("#   emergency stop in reach and nobody inside the robot's reach.")
    h("# - The arm first moves to q0 with movej along a joint-space path: make sure that")
    h("#   path and the whole trajectory's workspace are free of obstacles and cables.")
    h("# - The robot's own safety configuration (joint speed/position limits, stopping")
    h("#   time, momentum) still applies and may slow down or stop the motion; do not")
    h("#   relax it for this program.")
    h("# - Set the real payload (mass, centre of gravity) before running.")
    h(f"# - Velocity mode: speedj every {dt:g} s. Without position feedback (kp = 0, as in")
    h("#   the paper) the executed path may drift slightly from the nominal one; log the")
    h("#   actual q, qd and currents (e.g. RTDE at 500 Hz) for identification.")
    h("# - If the controller reports that the program is too slow for the cycle, export")
    h("#   with a longer cycle (--dt 0.004 or 0.008).")
    h("")
    return lines


def _declarations(
    traj: Trajectory, name: str, dt: float, steps: int, kp: float, amax: float
) -> list[str]:
    """The program's ``def`` line and its local variables: the settings and the
    trajectory's coefficients (flat, joint-major) and the loop's working variables."""
    n = traj.harmonics
    c = traj.c_pol
    # velocity polynomial: d/dτ Σ c_m τ^m = Σ_{m>=1} m c_m τ^(m-1)
    dc = c[:, 1:] * np.arange(1, 6)
    lines: list[str] = []
    h = lines.append
    h(f"def {name}():")
    h(f"  local N = {n}")
    h(f"  local T = {_num(traj.period)}")
    h(f"  local wf = {_num(traj.wf)}")
    h(f"  local dt = {_num(dt)}")
    h(f"  local steps = {steps}")
    h(f"  local kp = {_num(kp)}")
    h(f"  local q0 = {_flat(traj.q0)}")
    h("  # a, b: Fourier coefficients (rad/s), joint-major, a[i*N + k] = a_(i+1),(k+1)")
    h(f"  local a = {_flat(traj.a)}")
    h(f"  local b = {_flat(traj.b)}")
    h("  # c: quintic in seconds, lowest power first, c[i*6 + m] = c_(i+1),m")
    h(f"  local c = {_flat(c)}")
    h("  # dc: its time derivative, dc[i*5 + m] = (m+1) c_(i+1),(m+1)")
    h(f"  local dc = {_flat(dc)}")
    h(f"  local amax = {_num(amax)}")
    zeros_n = "[" + ", ".join(["0.0"] * n) + "]"
    h(f"  local sk = {zeros_n}")
    h(f"  local ck = {zeros_n}")
    h("  local qd = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]")
    h("  local qa = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]")
    for var in ("t", "tau", "s1", "c1", "v", "p"):
        h(f"  local {var} = 0.0")
    for var in ("step", "i", "k"):
        h(f"  local {var} = 0")
    return lines


def _motion(name: str, movej_speed: float, movej_acc: float) -> list[str]:
    """The program's motion: movej to q0, the speedj loop evaluating the trajectory on
    the controller every cycle (with the optional position feedback), stopj; then the
    call of ``name``."""
    lines: list[str] = []
    h = lines.append
    h('  textmsg("ursafe: moving to q0")')
    h(f"  movej(q0, a={_num(movej_acc)}, v={_num(movej_speed)})")
    h('  textmsg("ursafe: excitation trajectory, steps = ", steps)')
    h("  while step < steps:")
    h("    t = step * dt")
    h("    tau = t - floor(t / T) * T")
    h("    s1 = sin(wf * tau)")
    h("    c1 = cos(wf * tau)")
    h("    sk[0] = s1")
    h("    ck[0] = c1")
    h("    k = 1")
    h("    while k < N:")
    h("      sk[k] = sk[k - 1] * c1 + ck[k - 1] * s1")
    h("      ck[k] = ck[k - 1] * c1 - sk[k - 1] * s1")
    h("      k = k + 1")
    h("    end")
    h("    if kp > 0.0:")
    h("      qa = get_actual_joint_positions()")
    h("    end")
    h("    i = 0")
    h("    while i < 6:")
    h("      v = dc[i * 5] + tau * (dc[i * 5 + 1] + tau * (dc[i * 5 + 2] + tau * "
      "(dc[i * 5 + 3] + tau * dc[i * 5 + 4])))")  # fmt: skip
    h("      k = 0")
    h("      while k < N:")
    h("        v = v + a[i * N + k] * ck[k] + b[i * N + k] * sk[k]")
    h("        k = k + 1")
    h("      end")
    h("      if kp > 0.0:")
    h("        p = c[i * 6] + tau * (c[i * 6 + 1] + tau * (c[i * 6 + 2] + tau * "
      "(c[i * 6 + 3] + tau * (c[i * 6 + 4] + tau * c[i * 6 + 5]))))")  # fmt: skip
    h("        k = 0")
    h("        while k < N:")
    h("          p = p + (a[i * N + k] * sk[k] - b[i * N + k] * ck[k]) / (wf * (k + 1))")
    h("          k = k + 1")
    h("        end")
    h("        v = v + kp * (p - qa[i])")
    h("      end")
    h("      qd[i] = v")
    h("      i = i + 1")
    h("    end")
    h("    speedj(qd, amax, dt)")
    h("    step = step + 1")
    h("  end")
    h("  stopj(amax)")
    h('  textmsg("ursafe: trajectory done")')
    h("end")
    h("")
    h(f"{name}()")
    return lines
