"""Every command, walked from the click group, on bad input files.

For each command that reads a file, every input path (arguments and options whose
type is a path and that are not outputs) is given the same bad file: missing,
empty, garbage bytes, or a directory. Each must end with a documented non-zero
exit code (2 usage, 3 not evaluated, 4 bad input), one ``error:`` line (or click's
usage message), no traceback, no "unexpected" internal error, the bad input
unchanged and no output written. Commands added later are walked too.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from ursafe.cli.common import OUTPUT_FLAGS, OUTPUT_NAMES
from ursafe.cli.main import main

#: Non-path arguments some commands require, with a harmless value.
PLACEHOLDERS = {"host": "127.0.0.1", "n": "2", "count": "2"}


def leaf_commands(group: click.Group, prefix: tuple[str, ...] = ()):
    for name, cmd in group.commands.items():
        if isinstance(cmd, click.Group):
            yield from leaf_commands(cmd, (*prefix, name))
        else:
            yield (*prefix, name), cmd


def _is_output(p: click.Parameter) -> bool:
    flags = set(getattr(p, "opts", [])) if isinstance(p, click.Option) else set()
    return (p.name or "") in OUTPUT_NAMES or bool(flags & OUTPUT_FLAGS)


def _path_inputs(cmd: click.Command) -> list[click.Parameter]:
    return [p for p in cmd.params if isinstance(p.type, click.Path) and not _is_output(p)]


def _is_config(p: click.Parameter) -> bool:
    return (p.name or "") in ("config", "config_path")


def build_args(cmd: click.Command, bad: Path, out_dir: Path) -> list[str] | None:
    """Arguments that feed ``bad`` to every input path; None if the command cannot run.

    An empty file is a valid (empty) TOML config, so config options get the bad file
    only when it is not empty; a command whose only inputs are configs is then skipped.
    """
    empty = bad.is_file() and bad.stat().st_size == 0
    if empty and all(_is_config(p) for p in _path_inputs(cmd)):
        return None
    args: list[str] = []
    for p in cmd.params:
        if isinstance(p, click.Argument):
            if isinstance(p.type, click.Path):
                value = str(out_dir / "out") if _is_output(p) else str(bad)
            elif (p.name or "") in PLACEHOLDERS:
                value = PLACEHOLDERS[p.name or ""]
            else:
                return None
            args.append(value)
        elif isinstance(p, click.Option) and not p.is_flag and p.opts:
            flag = max(p.opts, key=len)
            if isinstance(p.type, click.Path):
                if _is_output(p):
                    if p.required:
                        args += [flag, str(out_dir / ("out" + (bad.suffix or ".json")))]
                elif not (empty and _is_config(p)):
                    args += [flag, str(bad)]
            elif p.required:
                if isinstance(p.type, click.types.FloatParamType | click.types.IntParamType):
                    args += [flag, "1"]
                elif isinstance(p.type, click.Choice):
                    args += [flag, str(p.type.choices[0])]
                else:
                    return None
    return args


def _commands():
    return [(path, cmd) for path, cmd in leaf_commands(main) if _path_inputs(cmd)]


BAD_FILES = {
    "missing": None,
    "empty": b"",
    "garbage": bytes(range(256)) * 4,
    "directory": "dir",
}


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
@pytest.mark.parametrize("path,cmd", _commands(), ids=[" ".join(p) for p, _ in _commands()])
def test_bad_input_file_gives_one_line_and_a_documented_code(tmp_path, path, cmd, kind):
    suffix = {"missing": ".h5", "empty": ".json", "garbage": ".h5", "directory": ""}[kind]
    bad = tmp_path / f"bad-{kind}{suffix}"
    content = BAD_FILES[kind]
    if content == "dir":
        bad.mkdir()
    elif content is not None:
        bad.write_bytes(content)
    out_dir = tmp_path / "outputs"
    out_dir.mkdir()
    args = build_args(cmd, bad, out_dir)
    if args is None:
        pytest.skip(f"{' '.join(path)}: empty config is valid, or args not suppliable")
    before = hashlib.sha256(bad.read_bytes()).hexdigest() if bad.is_file() else None
    r = CliRunner().invoke(main, [*path, *args])
    text = r.output
    assert r.exit_code in (2, 3, 4), (path, args, r.exit_code, text)
    assert "Traceback" not in text and "unexpected" not in text, (path, text)
    assert r.exception is None or isinstance(r.exception, SystemExit), (path, repr(r.exception))
    if r.exit_code != 2:
        errors = [ln for ln in text.splitlines() if ln.startswith("error:")]
        assert len(errors) == 1, (path, text)
    if before is not None:
        assert hashlib.sha256(bad.read_bytes()).hexdigest() == before
    assert not any(out_dir.iterdir()), (path, list(out_dir.iterdir()))
