"""A user config is checked against the default before any stage runs (configcheck)."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from ursafe.cli.main import main as cli
from ursafe.config import load_config
from ursafe.errors import InputError

BAD = [
    ("[processing]\norder = 'five'\n", "[processing] order = 'five': expected an integer"),
    ("[processing]\nvelocity_cutoff = '7.5'\n", "[processing] velocity_cutoff"),
    ("[processing]\norder = 0\n", "[processing] order = 0: must be between 1 and 10"),
    ("[processing]\norder = 500\n", "[processing] order = 500: must be between 1 and 10"),
    ("[observers.ndob]\nbogus = 1\n", "unknown key [observers.ndob] bogus"),
    ("[observers.ndob]\nbeta = -5\n", "[observers.ndob] beta = -5: expected > 0"),
    ("[observers.kalman]\nQ_tau = nan\n", "[observers.kalman] Q_tau = nan: expected finite"),
    ("[detection]\nmin_coverage = 0\n", "[detection] min_coverage = 0: must be in (0, 1]"),
    ("[processing]\ntrim_end = -5.0\n", "must be >= 0"),
    ("[processing]\nresample = 'no'\n", "[processing] resample = 'no': expected true or false"),
    ("[simulation]\nlog_rate = true\n", "[simulation] log_rate = True: expected a number"),
    ("[simulation]\nseed = 1.5\n", "[simulation] seed = 1.5: expected an integer"),
    ("[simulation]\npayload_com = 5\n", "[simulation] payload_com = 5: expected a list"),
    ("[simulation]\npayload_com = ['a']\n", "expected a list of numbers"),
    ("[thresholds]\nmargin = 'ten'\n", "[thresholds] margin"),
    ("[thresholds]\nkind = 'dinamic'\n", "one of 'static', 'dynamic'"),
    ("[detection]\nobservers = 'ndob'\n", "[detection] observers = 'ndob': expected a list"),
    ("[detection]\nobservers = [5]\n", "expected a list of strings"),
    ("[detection]\ndual = [3]\n", "[detection] dual = [3]: expected a list of strings"),
    ("[detection]\nmin_samples = 0\n", "[detection] min_samples = 0: must be >= 1"),
    ("[detection]\nmerge_gap = -1.0\n", "[detection] merge_gap"),
    ("[observers]\nmomentum = 5\n", "[observers.momentum] must be a table"),
    ("[observers.momentum]\ngain = 'x'\n", "expected a number or a list of numbers"),
    ("[estimation]\nmethod = 'lsq'\n", "one of 'ols', 'wls', 'pc'"),
    ("[estimation]\nfixed_drive_gains = 5\n", "[estimation.fixed_drive_gains] must be a table"),
    ("model = 'x'\n", "[model] must be a table"),
    ("[trajectory]\ngrid_dt = 0.0\n", "[trajectory] grid_dt = 0.0: must be > 0"),
    ("[trajectory]\nmovej_speed = -1.0\n", "[trajectory] movej_speed"),
    ("[evaluate]\ncollisions = true\n", "[evaluate] collisions = True: expected an integer"),
    ("[thresholds]\nmarign = 0.1\n", "unknown key [thresholds] marign (did you mean 'margin'?)"),
    ("[thresold]\nmargin = 0.1\n", "unknown section [thresold] (did you mean 'thresholds'?)"),
    ("[model]\ngravity = [0.0, 0.0, 9.81]\n", "built into the generated model"),
    ("[observers.ndob]\nbound_seed = [1, 2]\n", "[observers.ndob] bound_seed"),
    ("[observers.ndob]\nbound_samples = 2.5\n", "expected an integer"),
    ("[simulation]\ndrive_gains = []\n", "expected a non-empty list of numbers"),
]


@pytest.mark.parametrize("text, message", BAD)
def test_bad_config_names_file_and_key(tmp_path, text, message) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(InputError) as exc:
        load_config(p)
    assert str(p) in str(exc.value)
    assert message in str(exc.value)


GOOD = [
    "[processing]\norder = 4\nvelocity_cutoff = 8\n",  # an int where a number is expected
    "[observers.momentum]\ngain = 60.0\n",  # a scalar for a per-joint list
    "[observers.kalman]\nQ_tau = [100, 200, 100, 100, 100, 100]\n",  # and the reverse
    "[observers.ndob]\nxi = 20.0\nsigma2 = 15.0\n",  # tuning keys not in the default
    "[estimation]\nfixed_drive_gains = { 1 = 10.0 }\n",
    "[identify]\nsource = 'logs'\nunloaded = 'a.csv'\n[identify.rows]\nunloaded = [1, 9]\n",
    "[detection]\ndual = ['bandpass,ndob:beta=5']\n",
    "[simulation]\npayload_radius = 0.0\n",  # a point-mass payload
    "[model]\ngravity = [0.0, 0.0, -9.81]\n",  # older configs: the only value there is
    "[estimation]\nfixed_drive_gains = ['1=10.0']\n",  # the CLI's syntax
    "[run]\ncollisions = []\n",  # no collisions: thresholds and false positives only
]


@pytest.mark.parametrize("text", GOOD)
def test_good_configs_pass(tmp_path, text) -> None:
    p = tmp_path / "good.toml"
    p.write_text(text)
    load_config(p)


def test_project_configs_pass() -> None:
    from ursafe.config import CONFIG_DIR

    for p in sorted(CONFIG_DIR.glob("*.toml")):
        load_config(p)


def test_integer_keys_reject_truncation_and_booleans() -> None:
    """An integer key (the typed section's field) takes an integer; 2.7, true and a string
    are refused naming [section] key, never truncated or read as 1."""
    from ursafe.settings import Settings

    assert Settings.from_config({"processing": {"order": 3}}).processing.order == 3
    for v in (2.7, True, "x"):
        with pytest.raises(InputError, match=r"\[processing\] order"):
            Settings.from_config({"processing": {"order": v}})


def test_cli_reports_a_bad_config_in_one_line(tmp_path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("[trajectory]\ngrid_dt = 0.0\n")
    from ursafe.config import TRAJECTORY_DIR

    traj = str(TRAJECTORY_DIR / "default.json")
    r = CliRunner().invoke(cli, ["trajectory", "show", traj, "-c", str(p)])
    assert r.exit_code != 0
    assert r.output.strip().startswith("error:") and len(r.output.strip().splitlines()) == 1
    assert "grid_dt" in r.output and "Traceback" not in r.output


def test_non_utf8_config_names_the_file(tmp_path) -> None:
    p = tmp_path / "latin1.toml"
    p.write_bytes(b"# \xff\xfe\n[processing]\n")
    with pytest.raises(InputError, match="latin1.toml: not a UTF-8"):
        load_config(p)


def test_run_rejects_a_bad_collision_spec_before_identifying(tmp_path) -> None:
    from ursafe.workflows.run import run_all

    cfg = load_config()
    cfg["run"] = dict(cfg["run"], collisions=["hrd:t=5"])
    with pytest.raises(InputError, match=r"\[run\] collisions"):
        run_all(cfg, tmp_path / "out", lambda m: None)
    assert not (tmp_path / "out").exists()  # nothing written


def test_cli_rejects_non_finite_margins(tmp_path) -> None:
    r = CliRunner().invoke(
        cli, ["thresholds", "m.json", "f.h5", "--margin", "nan", "-o", str(tmp_path / "t.json")]
    )
    assert r.exit_code != 0 and "not a finite number" in r.output
    assert not (tmp_path / "t.json").exists()
