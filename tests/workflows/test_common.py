"""The workflows take their inputs as arguments: the data folder is ``data_dir``."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from ursafe.errors import InputError
from ursafe.settings.pipeline import IdentifySection
from ursafe.workflows.common import data_folder, md_row, resolve_path

WORKFLOWS = Path(__file__).resolve().parents[2] / "ursafe" / "workflows"


def test_the_data_folder_is_the_argument_else_the_config_path(tmp_path) -> None:
    assert data_folder(IdentifySection(data_dir="/elsewhere"), tmp_path) == tmp_path
    assert data_folder(IdentifySection(data_dir=str(tmp_path))) == tmp_path
    assert data_folder(IdentifySection()) is None


def test_an_environment_variable_in_the_config_needs_the_folder_given(monkeypatch) -> None:
    monkeypatch.setenv("URSAFE_DATA", "/somewhere")
    with pytest.raises(InputError, match=r"data_dir = '\$URSAFE_DATA'.*--data"):
        data_folder(IdentifySection(data_dir="$URSAFE_DATA"))


def test_the_cli_resolves_the_config_folder_without_writing_the_environment(
    tmp_path, monkeypatch
) -> None:
    from ursafe.cli.common import resolve_data_dir
    from ursafe.settings import Settings

    monkeypatch.setenv("URSAFE_TEST_LOGS", str(tmp_path))
    before = dict(os.environ)
    cfg = Settings.from_config({"identify": {"data_dir": "$URSAFE_TEST_LOGS"}})
    assert resolve_data_dir(None, cfg) == tmp_path
    assert resolve_data_dir(tmp_path, Settings()) == tmp_path.resolve()
    unset = Settings.from_config({"identify": {"data_dir": "$URSAFE_UNSET_X"}})
    assert resolve_data_dir(None, unset) is None
    with pytest.raises(InputError, match="data folder not found"):
        resolve_data_dir(tmp_path / "missing", cfg)
    assert dict(os.environ) == before


def test_no_workflow_reads_the_environment() -> None:
    for path in sorted(WORKFLOWS.glob("*.py")):
        text = path.read_text(encoding="utf-8")
        for word in ("os.environ", "getenv", "expandvars"):
            assert word not in text, (path.name, word)


def test_relative_names_are_found_in_the_folder_given(tmp_path) -> None:
    (tmp_path / "a.csv").write_text("")
    assert resolve_path("a.csv", tmp_path) == tmp_path / "a.csv"
    assert resolve_path("default.json").is_file()  # the committed trajectories
    assert resolve_path("nowhere.csv", tmp_path) == Path("nowhere.csv")
    assert md_row([1, "x"]) == "| 1 | x |"
