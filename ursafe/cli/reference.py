"""The Markdown CLI reference, generated from the live click commands.

``python -m ursafe.cli.reference > docs/cli-reference.md`` (what ``make docs`` runs)
walks the ``ursafe`` click group (nested groups included) and prints, for every
command, its usage line, help text, arguments and options (type, default, help).
The output depends only on the click definitions, never on the terminal, so the
committed page can be checked against a fresh generation
(``tests/cli/test_reference.py``).
"""

from __future__ import annotations

import inspect
import sys
from collections.abc import Iterator
from pathlib import PurePath
from typing import Any

import click

__all__ = ["iter_commands", "render", "main"]

INTRO = """\
Generated from the click commands by `python -m ursafe.cli.reference` (`make docs`);
do not edit by hand: `tests/cli/test_reference.py` fails when this page and the CLI
disagree. The [user guide](user-guide.md) shows the commands in use, step by step;
the files they read and write are described in [formats.md](formats.md).

Conventions: every command accepts `-h` / `--help`. A default shown as "–" means
the value comes from the configuration (`-c/--config FILE`, merged over
`configs/ur10e.toml`; the help text names the key) or that the option is simply
absent when not given. Progress messages go to stderr, so `--json` output on
stdout can be piped.

Exit codes, the same for every command (`ursafe.errors`; with several logs the most
severe wins, see [formats.md](formats.md#exit-codes)):

| code | meaning |
|---|---|
| 0 | ok (`detect`: every log evaluated and clear) |
| 1 | a collision was found (`detect`, `monitor`, `fleet`) |
| 2 | usage error (unknown option, missing argument, bad or non-finite value) |
| 3 | a log that could not be evaluated (too short, too little coverage) |
| 4 | bad input or a failed solve (one line naming the file and the problem) |
| 5 | internal error (please report it) |
| 130 | interrupted (Ctrl-C) |
"""


def _context(cmd: click.Command, name: str, parent: click.Context | None) -> click.Context:
    return click.Context(cmd, info_name=name, parent=parent, **(cmd.context_settings or {}))


def iter_commands(
    group: click.Command, name: str = "ursafe", parent: click.Context | None = None
) -> Iterator[tuple[click.Context, click.Command]]:
    """``(context, command)`` for ``group`` and every command below it, depth first.

    Commands come in registration order (``ursafe.cli.main.CLI_MODULES``: the
    roadmap's order), not alphabetically.
    """
    ctx = _context(group, name, parent)
    yield ctx, group
    if isinstance(group, click.Group):
        for sub_name, sub in group.commands.items():
            if getattr(sub, "hidden", False):
                continue
            yield from iter_commands(sub, sub_name, ctx)


def _help_text(cmd: click.Command) -> str:
    text = inspect.cleandoc(cmd.help or "").split("\f", 1)[0]
    lines = [ln for ln in text.splitlines() if ln.strip() != "\b"]
    return "\n".join(lines).strip()


def _short_help(cmd: click.Command) -> str:
    if cmd.short_help:
        return cmd.short_help
    text = _help_text(cmd)
    first = text.split("\n\n", 1)[0]
    return " ".join(first.split())


def _escape_html(text: str) -> str:
    """``<`` outside code spans as ``&lt;`` (``N<N>`` would be read as an HTML tag)."""
    parts = text.split("`")
    return "`".join(p if k % 2 else p.replace("<", "&lt;") for k, p in enumerate(parts))


def _cell(text: Any) -> str:
    """Table cell text: one line, pipes escaped."""
    return _escape_html(" ".join(str(text).split())).replace("|", "\\|")


def _unset(value: Any) -> bool:
    """Click's "no default" markers (``None``, empty, click >= 8.3's ``UNSET`` sentinel)."""
    if value is None or (isinstance(value, tuple | list) and not value):
        return True
    return type(value).__name__ == "Sentinel"


def _type_name(param: click.Parameter) -> str:
    t = param.type
    if isinstance(param, click.Option) and param.is_flag and not param.count:
        return "flag"
    if isinstance(t, click.Choice):
        return "one of " + ", ".join(f"`{c}`" for c in t.choices)
    if isinstance(t, click.Path):
        kind = "file" if not t.dir_okay else "directory" if not t.file_okay else "path"
        return kind + (" (must exist)" if t.exists else "")
    names = {"integer": "integer", "float": "number", "text": "text", "boolean": "boolean"}
    base = names.get(t.name, t.name)
    if isinstance(t, click.types.IntRange | click.types.FloatRange):
        base = t.name
    return base


def _default(param: click.Parameter, ctx: click.Context) -> str:
    if param.required:
        return "required"
    try:
        value = param.get_default(ctx, call=False)
    except Exception:  # pragma: no cover - a default that cannot be resolved offline
        value = None
    if callable(value):
        return "(computed)"
    if isinstance(param, click.Option) and param.is_flag and not param.count:
        return "on" if value else "off"
    if _unset(value):
        return "–"
    if isinstance(value, PurePath):
        value = value.as_posix()
    if isinstance(value, list | tuple):
        return "`" + ", ".join(str(v) for v in value) + "`"
    return f"`{value}`"


def _option_flags(param: click.Option, ctx: click.Context) -> str:
    flags = ", ".join([*param.opts, *param.secondary_opts])
    if param.is_flag and not param.count:
        return f"`{flags}`"
    return f"`{flags} {param.make_metavar(ctx)}`".replace("|", "\\|")


def _anchor(path: str) -> str:
    """GitHub's anchor of a heading `` `path` `` (lower case, spaces to hyphens)."""
    return "".join(c for c in path.lower().replace(" ", "-") if c.isalnum() or c in "-_")


def _render_command(ctx: click.Context, cmd: click.Command) -> list[str]:
    path = ctx.command_path
    depth = len(path.split())  # 1 = the root group, 2 = a command, 3 = a subcommand
    lines = [f"{'#' * min(max(depth, 2), 6)} `{path}`", ""]
    text = _help_text(cmd)
    if text:
        lines += [_escape_html(text), ""]
    usage = " ".join([path, *cmd.collect_usage_pieces(ctx)])
    lines += ["```", usage, "```", ""]
    params = cmd.get_params(ctx)
    args = [p for p in params if isinstance(p, click.Argument)]
    opts = [p for p in params if isinstance(p, click.Option) and not p.hidden]
    if args:
        lines += ["Arguments:", "", "| argument | type | |", "|---|---|---|"]
        for a in args:
            notes = ["required" if a.required else "optional"]
            if a.nargs == -1:
                notes.append("one or more" if a.required else "any number")
            lines.append(f"| `{a.make_metavar(ctx)}` | {_type_name(a)} | {', '.join(notes)} |")
        lines.append("")
    if opts:
        lines += ["Options:", "", "| option | type | default | description |", "|---|---|---|---|"]
        for o in opts:
            typ = _type_name(o) + (", repeatable" if o.multiple else "")
            lines.append(
                f"| {_option_flags(o, ctx)} | {typ} | {_default(o, ctx)} | {_cell(o.help or '')} |"
            )
        lines.append("")
    if isinstance(cmd, click.Group) and depth > 1:
        lines += ["Subcommands:", "", "| command | summary |", "|---|---|"]
        for name, sub in cmd.commands.items():
            sub_path = f"{path} {name}"
            lines.append(f"| [`{sub_path}`](#{_anchor(sub_path)}) | {_cell(_short_help(sub))} |")
        lines.append("")
    return lines


def render(group: click.Command | None = None, name: str = "ursafe") -> str:
    """The whole reference as Markdown (``group`` defaults to ``ursafe.cli.main:main``)."""
    if group is None:
        from ursafe.cli.main import main

        group = main
    entries = list(iter_commands(group, name))
    lines = [f"# `{name}` command-line reference", "", INTRO.rstrip(), ""]
    lines += ["| command | summary |", "|---|---|"]
    for ctx, cmd in entries[1:]:
        lines.append(
            f"| [`{ctx.command_path}`](#{_anchor(ctx.command_path)}) | {_cell(_short_help(cmd))} |"
        )
    lines.append("")
    for ctx, cmd in entries:
        lines += _render_command(ctx, cmd)
    return "\n".join(lines).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    """Print the reference on stdout (UTF-8 whatever the locale)."""
    text = render()
    out = getattr(sys.stdout, "buffer", None)
    if out is not None:
        out.write(text.encode("utf-8"))
        out.flush()
    else:  # pragma: no cover - a text-only stream
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
