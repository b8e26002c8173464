"""Progress lines: stages numbered without gaps, time-left estimates."""

from __future__ import annotations

import pytest

from ursafe.errors import InputError
from ursafe.progress import Steps, eta


def test_eta_extrapolates_linearly() -> None:
    assert eta(1, 4, 10.0) == "elapsed 10 s, ~30 s left"
    assert eta(3, 3, 75.0) == "elapsed 1 min 15 s, ~0 s left"
    assert eta(0, 5, 2.0) == "elapsed 2 s"  # nothing done yet: no estimate


def test_steps_are_numbered_without_gaps() -> None:
    lines: list[str] = []
    s = Steps(["a", "b", "c"], lines.append, "run ")
    for name in ("a", "b", "c"):
        s.next(name)
    assert [ln.split(" (")[0] for ln in lines] == ["run [1/3] a", "run [2/3] b", "run [3/3] c"]
    with pytest.raises(ValueError, match="not the next"):
        s.next("d")
    with pytest.raises(ValueError, match="not the next"):
        Steps(["a", "b"], lines.append).next("b")


def test_identify_stages_are_consecutive(quick_config, tmp_path) -> None:
    """`ursafe identify` on recorded logs and on the simulator: [k/n] with k = 1..n."""
    import re

    from ursafe.workflows.identify import run_identify

    lines: list[str] = []
    cfg = {**quick_config, "identify": {**quick_config["identify"], "source": "logs"}}
    with pytest.raises(InputError, match="not given"):  # no logs named: stops at stage 2
        run_identify(cfg, tmp_path, lines.append)
    got = [re.match(r"identify \[(\d+)/(\d+)\]", ln) for ln in lines]
    got = [(int(m.group(1)), int(m.group(2))) for m in got if m]
    assert got and [k for k, _ in got] == list(range(1, len(got) + 1))
    assert all(n == got[0][1] for _, n in got)


def _check_drive_gain_lines(lines: list[str]) -> None:
    """Step 6a's lines: the transition search a line per joint and sweep with the time
    left, then the gains' fit, then how long it took."""
    import re

    search = [
        re.match(
            r"  Coulomb transitions for the drive gains: joint (\d) of 6, sweep (\d) of 2 "
            r"\(elapsed \d+ s, ~\d+ s left\)$",
            ln,
        )
        for ln in lines
    ]
    got = [(int(m.group(2)), int(m.group(1))) for m in search if m]
    assert got == [(sw, j) for sw in (1, 2) for j in range(1, 7)]
    k = next(i for i, m in enumerate(search) if m and (m.group(1), m.group(2)) == ("6", "2"))
    assert lines[k + 1] == "  drive gains: output-error fit of the unloaded / loaded pair"
    assert re.fullmatch(r"  drive gains: done in \d+\.\d s", lines[k + 2])


def test_the_drive_gain_step_reports_progress_in_identify(identify_progress) -> None:
    """Step 6a says where it is, in the lines of the suite's shared identification
    (``ursafe identify`` on the simulated UR10e): the check of the slow test below."""
    k = next(i for i, ln in enumerate(identify_progress) if "drive gains and parameter" in ln)
    _check_drive_gain_lines(identify_progress[k + 1 :])


@pytest.mark.slow  # its own drive-gain estimation (~6 s); the fast test above reads identify's
def test_the_drive_gain_step_reports_progress() -> None:
    """Step 6a says where it is: the transition search a line per joint and sweep with
    the time left, then the gains' fit, then how long it took."""

    from tests.conftest import random_trajectory
    from ursafe.config import load_config
    from ursafe.estimation.drive_gains import drive_gains_from_config
    from ursafe.experiment.simulate import SimulationSettings, simulate
    from ursafe.model import load_robot
    from ursafe.processing.filtering import process, signals

    robot = load_robot()
    tr = random_trajectory(3, period=6.0, harmonics=4, scale=0.2)
    s = SimulationSettings()
    runs = [
        signals(
            process(
                simulate(tr.evaluate, tr.period, s.replace(seed=k), payload_mass=m, robot=robot)
            ),
            name,
        )
        for k, (name, m) in enumerate((("unloaded", 0.0), ("loaded", 2.805)))
    ]
    lines: list[str] = []
    cfg = load_config()
    dg = drive_gains_from_config(
        robot, robot.base(), runs[0], runs[1], 2.805, cfg["estimation"], None, lines.append
    )
    assert dg.gains.shape == (6,)
    _check_drive_gain_lines(lines)


def test_identify_passes_its_progress_to_the_drive_gain_step(quick_config, tmp_path, monkeypatch):
    """`ursafe identify` (and so `ursafe run`) hands its progress callable to step 6a.

    The experiments run a 4 s random trajectory (the identification, loaded and
    validation runs; the slow run 12 s): what is checked does not depend on their length."""
    from tests.conftest import random_trajectory
    from ursafe.estimation import drive_gains
    from ursafe.trajectory.fileformat import save_trajectory
    from ursafe.workflows.identify import run_identify

    class Stop(Exception):
        pass

    def fake(*args, **kwargs):
        say = args[7] if len(args) > 7 else kwargs["say"]
        say("  (the drive-gain step's own line)")
        raise Stop

    monkeypatch.setattr(drive_gains, "drive_gains_from_config", fake)
    short = save_trajectory(
        tmp_path / "short.json", random_trajectory(3, period=4.0, harmonics=3, scale=0.1)
    )
    ident = {**quick_config["identify"], "trajectory": str(short)}
    cfg = {**quick_config, "identify": {**ident, "validation_trajectory": str(short)}}
    lines: list[str] = []
    with pytest.raises(Stop):
        run_identify(cfg, tmp_path / "out", lines.append)
    assert any("(4 runs)" in ln for ln in lines)  # the slow run too
    k = next(i for i, ln in enumerate(lines) if "drive gains and parameter estimation" in ln)
    assert "  (the drive-gain step's own line)" in lines[k + 1 :]
