"""docs/api.md: the identify -> observe -> detect example runs as written, and every
stage package exposes what the page says it does."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
API = ROOT / "docs" / "api.md"


def _example() -> str:
    blocks = re.findall(r"```python\n(.*?)```", API.read_text(), flags=re.S)
    assert len(blocks) == 1, "docs/api.md: one Python example expected"
    return blocks[0]


def test_api_example_runs(identified, quick_config, monkeypatch, capsys) -> None:
    """The page's block, run as written; only its identification is served by the suite's
    shared one (``identified``: the same config's identification, run once per session)."""
    import ursafe.workflows

    code = _example()
    assert code.count('"out/api/identify"') == 1
    calls = []

    def shared_identify(cfg, outdir, *args, **kwargs):
        same = {k: v for k, v in cfg.items() if k != "run"}
        assert same == {k: v for k, v in quick_config.items() if k != "run"}
        calls.append(outdir)
        return identified

    monkeypatch.setattr(ursafe.workflows, "run_identify", shared_identify)
    monkeypatch.chdir(ROOT)  # the page's paths are relative to the checkout, as in the README
    ns: dict = {}
    exec(compile(code, str(API), "exec"), ns)
    assert calls == ["out/api/identify"]
    report, estimates = ns["report"], ns["estimates"]
    # the brick at the wrist (t = 8 s, 30 ms) is found, shortly after it starts
    assert report.first_detection is not None
    assert 8.0 <= report.first_detection <= 8.1, report.first_detection
    assert estimates["momentum"].shape == (ns["hit"].t.size, 6)
    assert np.isfinite(estimates["momentum"]).all()
    assert "8.0" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("package", "names"),
    [
        ("ursafe.model", ["load_robot", "Robot", "payload_params"]),
        ("ursafe.trajectory", ["load_trajectory", "Trajectory", "Limits", "check_trajectory"]),
        ("ursafe.experiment", ["read_log", "write_log", "import_csv", "simulate"]),
        ("ursafe.processing", ["ProcessingConfig", "process", "signals", "Signals"]),
        ("ursafe.estimation", ["estimate_drive_gains", "estimate", "IdentifiedModel", "load_model"]),  # noqa: E501
        ("ursafe.validation", ["validate", "ValidationResult", "validate_logs"]),
        ("ursafe.observers", ["make_observer", "MomentumObserver", "LogTerms"]),
        ("ursafe.detection", ["DetectionSettings", "build_thresholds", "detect_log", "detect_logs"]),  # noqa: E501
        ("ursafe.workflows", ["run_identify", "run_all", "run_campaign"]),
    ],
)  # fmt: skip
def test_stage_packages_expose_their_api(package: str, names: list[str]) -> None:
    mod = importlib.import_module(package)
    for name in names:
        assert name in mod.__all__, (package, name)
        assert callable(getattr(mod, name)), (package, name)
    assert package in API.read_text()


def test_reading_a_model_does_not_load_the_solver() -> None:
    """Importing the estimation package (the model file reader) leaves cvxpy unloaded."""
    import subprocess
    import sys

    code = "import sys, ursafe.estimation, ursafe.detection; print('cvxpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
