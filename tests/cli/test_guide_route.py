"""The user guide's step-by-step route on the real logs gives what `ursafe identify` gives.

The guide quotes the numbers of ``docs/results-real/identify`` (the committed
reproduction, `make results-real`) for its step-by-step commands; this test runs
those commands (import with the ``[identify.rows]`` windows, process, drive-gains,
estimate, validate) and compares.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.cli.main import main

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT / "docs" / "results-real" / "identify"


def _run(*args: str):
    r = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return r


@pytest.mark.real
@pytest.mark.slow
def test_step_by_step_real_route_matches_identify(real_data, tmp_path) -> None:
    from ursafe.config import CONFIG_DIR, load_config

    cfg_path = CONFIG_DIR / "ur10e-real.toml"
    cfg = load_config(cfg_path)
    ident, rows = cfg["identify"], cfg["identify"]["rows"]
    raw, proc = tmp_path / "raw", tmp_path / "proc"
    names = {"identification": "ident", "unloaded": "unloaded", "loaded": "loaded",
             "validation": "val"}  # fmt: skip
    for key, short in names.items():
        args = ["import", real_data / ident[key], "-o", raw / f"{short}.h5"]
        if key in rows:
            args += ["--rows", f"{rows[key][0]},{rows[key][1]}"]
        if key == "loaded":
            args += ["--payload-mass", str(ident["payload_mass"])]
        _run(*args)
        _run("process", raw / f"{short}.h5", "-c", cfg_path, "-o", proc / f"{short}.h5")
    g = _run("drive-gains", proc / "unloaded.h5", proc / "loaded.h5", "--payload-mass",
             str(ident["payload_mass"]), "-c", cfg_path, "-o", tmp_path / "gains.json",
             "--json")  # fmt: skip
    _run("estimate", proc / "ident.h5", "--drive-gains", tmp_path / "gains.json", "-c", cfg_path,
         "-o", tmp_path / "model.json")  # fmt: skip
    v = _run("validate", tmp_path / "model.json", proc / "val.h5", "-c", cfg_path, "--json")
    gains = json.loads(g.stdout)["drive_gains"]
    rms = json.loads(v.stdout)["rms"]
    ref_gains = json.loads((REAL / "gains.json").read_text())["drive_gains"]
    ref_rms = json.loads((REAL / "validation.json").read_text())["rms"]["pc"]
    np.testing.assert_allclose(gains, ref_gains, rtol=1e-5, err_msg="drive gains")
    np.testing.assert_allclose(rms, ref_rms, rtol=1e-4, err_msg="validation RMS (pc)")
