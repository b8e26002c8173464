"""The generated CLI reference (``python -m ursafe.cli.reference``, ``make docs``)."""

from __future__ import annotations

import subprocess
import sys

import click
import pytest

from ursafe.cli.main import main
from ursafe.cli.reference import iter_commands, render
from ursafe.config import PROJECT_DIR

REFERENCE = PROJECT_DIR / "docs" / "cli-reference.md"


def _live_commands(group: click.Group, prefix: str = "ursafe"):
    """Every (path, command) of the live CLI, walked independently of the generator."""
    yield prefix, group
    for name, cmd in group.commands.items():
        path = f"{prefix} {name}"
        if isinstance(cmd, click.Group):
            yield from _live_commands(cmd, path)
        else:
            yield path, cmd


@pytest.fixture(scope="module")
def text() -> str:
    return render()


def _section(text: str, path: str) -> str:
    """The part of the page under the heading of ``path`` (up to the next heading)."""
    lines = text.splitlines()
    heads = [i for i, ln in enumerate(lines) if ln.lstrip("#").strip() == f"`{path}`"]
    assert len(heads) == 1, f"{path}: expected one heading, found {len(heads)}"
    start = heads[0] + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("#")), len(lines))
    return "\n".join(lines[start:end])


def test_every_command_has_a_section(text):
    live = dict(_live_commands(main))
    assert "ursafe trajectory optimize" in live  # nested groups are walked
    for path in live:
        sec = _section(text, path)
        assert f"```\n{path} " in sec, f"{path}: no usage line"
        if path != "ursafe":
            anchor = f"(#{path.replace(' ', '-')})"
            assert anchor in text, f"{path}: not in the table of contents"


def test_every_option_and_argument_is_listed(text):
    for path, cmd in _live_commands(main):
        sec = _section(text, path)
        ctx = click.Context(cmd, info_name=path.split()[-1])
        for p in cmd.get_params(ctx):
            if isinstance(p, click.Option) and p.hidden:
                continue  # a deprecated spelling kept for old scripts, not documented
            if isinstance(p, click.Option):
                for flag in (*p.opts, *p.secondary_opts):
                    assert flag in sec, f"{path}: option {flag} missing"
            else:
                assert f"`{p.make_metavar(ctx)}`" in sec, f"{path}: argument {p.name} missing"
        if cmd.help:
            first = cmd.help.strip().splitlines()[0].strip()
            assert first.replace("<", "&lt;") in sec, f"{path}: help text missing"


def test_defaults_and_types_are_shown(text):
    sim = _section(text, "ursafe simulate")
    assert "| `--payload-mass KG` | number | `0.0` |" in sim
    assert "| `--collision SPEC` | text, repeatable | – |" in sim
    assert "| `--noise-free` | flag | off |" in sim
    est = _section(text, "ursafe estimate")
    assert "one of `ols`, `wls`, `pc` | – | Estimator (default: [estimation] method" in est
    run = _section(text, "ursafe run")
    assert "| directory | `out/run` |" in run
    assert "Sentinel" not in text and "UNSET" not in text


def test_generator_walks_what_the_cli_has():
    generated = [ctx.command_path for ctx, _ in iter_commands(main)]
    groups = [p for p, c in _live_commands(main) if isinstance(c, click.Group)]
    assert set(generated) == {p for p, _ in _live_commands(main)} | set(groups)
    assert len(generated) == len(set(generated))


def test_committed_reference_is_up_to_date(text):
    assert REFERENCE.is_file(), "docs/cli-reference.md missing: run `make docs`"
    committed = REFERENCE.read_text(encoding="utf-8")
    assert committed == text, (
        "docs/cli-reference.md differs from the live CLI: regenerate it with `make docs` "
        "(python -m ursafe.cli.reference > docs/cli-reference.md)"
    )


def test_module_entry_point_prints_the_reference(text):
    out = subprocess.run(
        [sys.executable, "-m", "ursafe.cli.reference"],
        capture_output=True,
        check=True,
        cwd=PROJECT_DIR,
    )
    assert out.stdout.decode("utf-8") == text
    assert out.stderr == b""
