"""Outputs never replace an input: the one check every command and workflow uses.

An input is any file or folder a run reads, wherever it is named: a path on the
command line, a value of the config (``[identify] data_dir``, the log names of
``[identify]`` and ``[reproduce]`` resolved in the data folder, the trajectories of
``[identify]``/``[run]``, ``[model] urdf``, ...), the data folder (``--data``), the
entries of a fleet manifest. :func:`check_outputs` refuses, before any work, an
output that

* is the same file or folder as an input (through any name: a link, ``./x``), or
* is a folder the run replaces as a whole (``identify``, ``run``, ``reproduce``,
  ``reproduce-real``, ``crossval``: :func:`ursafe.io.atomic_dir`) and holds an input.

The error (:class:`OutputError`, exit 4) is one line naming the output, the input and
where the input was named; nothing is written and the inputs are untouched
(docs/formats.md, "Outputs and inputs").

Callers: :func:`ursafe.cli.common.handle_errors` (the command line's paths),
:func:`ursafe.cli.common.load_cli_config` and :func:`~ursafe.cli.common.resolve_data_dir`
(the config's values, the data folder), :func:`ursafe.io.staged` (the workflows
called from Python) and :func:`ursafe.fleet.workflow.check_outputs` (the manifest).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ursafe.errors import UrsafeError

if TYPE_CHECKING:
    from ursafe.settings import Settings

__all__ = ["OutputError", "check_outputs", "config_inputs"]

Named = tuple[str, "str | os.PathLike[str]"]

#: config values that are never paths (skipped: a file of that name is no input)
NOT_PATHS = frozenset({"model.robot"})


class OutputError(UrsafeError):
    """An output that would replace an input (exit 4, nothing written)."""


def _same(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return a.resolve() == b.resolve()
    except OSError:
        return False


def _inside(child: Path, folder: Path) -> bool:
    try:
        return child.resolve().is_relative_to(folder.resolve())
    except (OSError, RuntimeError):
        return False


def check_outputs(
    outputs: Iterable[Named],
    inputs: Iterable[Named],
    *,
    replaces_folder: bool = False,
) -> None:
    """Refuse an output that is an input, or (``replaces_folder``) a folder holding one.

    Parameters
    ----------
    outputs, inputs : ``(name, path)`` pairs; ``name`` says where the path was given
        (``-o``, ``[identify] data_dir``, ``manifest robot 'arm01' log``) for the message.
    replaces_folder : the outputs are folders replaced as a whole when the run succeeds.

    Raises
    ------
    OutputError
        One line: the output, the input it would replace and where that input was named.
    """
    ins = [(n, Path(p)) for n, p in inputs if p is not None and str(p) not in ("", "-")]
    for oname, o in outputs:
        if o is None or str(o) in ("", "-"):
            continue
        o = Path(o)
        for iname, i in ins:
            if _same(o, i):
                raise OutputError(
                    f"{o}: the output ({oname}) is the input {i} ({iname}); choose another"
                    " output path (nothing was written, the input is left untouched)"
                )
            if replaces_folder and _inside(i, o):
                raise OutputError(
                    f"{o}: the output folder ({oname}) contains the input {i} ({iname}), and a"
                    " successful run replaces the folder as a whole; choose another output"
                    " folder (nothing was written, the input is left untouched)"
                )


def _key(path: tuple[str, ...]) -> str:
    if len(path) == 1:
        return path[0]
    return f"[{'.'.join(path[:-1])}] {path[-1]}"


def _strings(doc: Any, path: tuple[str, ...] = ()) -> Iterable[tuple[str, str]]:
    if isinstance(doc, Mapping):
        for k, v in doc.items():
            yield from _strings(v, (*path, str(k)))
    elif isinstance(doc, list | tuple):
        for k, v in enumerate(doc):
            sub = (*path[:-1], f"{path[-1]}[{k}]") if path else (f"[{k}]",)
            yield from _strings(v, sub)
    elif isinstance(doc, str) and path and ".".join(path) not in NOT_PATHS:
        yield _key(path), doc


def config_inputs(
    settings: Settings,
    folders: Iterable[str | os.PathLike[str] | None] = (),
    *,
    expand_vars: bool = True,
) -> list[tuple[str, Path]]:
    """The existing files and folders the settings' string values name.

    The values are those of the settings as a config (:meth:`Settings.to_mapping
    <ursafe.settings.core.Section.to_mapping>`, the free keys of ``[identify]`` too).

    Every string value (in lists too) is taken as a path with ``~`` and (``expand_vars``,
    the CLI's way; the library expands none) ``$NAME`` expanded (a value with a ``$``
    left is skipped): as given when absolute,
    else relative to the working folder and to each of ``folders`` (the data folder,
    ``trajectories/``, ``configs/``). Only paths that exist are returned, each with
    the ``[section] key`` that names it. The built-in folders are always searched.
    """
    from ursafe.config import CONFIG_DIR, TRAJECTORY_DIR

    bases = [Path(f) for f in folders if f is not None and str(f) != ""]
    bases += [TRAJECTORY_DIR, CONFIG_DIR]
    out: list[tuple[str, Path]] = []
    seen: set[tuple[str, str]] = set()
    for key, value in _strings(settings.to_mapping()):
        text = value.strip()
        if not text or len(text) > 4096 or "\n" in text or "\x00" in text:
            continue
        expanded = os.path.expanduser(os.path.expandvars(text) if expand_vars else text)
        if "$" in expanded:
            continue
        p = Path(expanded)
        cands = [p] if p.is_absolute() else [p, *(b / p for b in bases)]
        for c in cands:
            try:
                if not c.exists():
                    continue
            except (OSError, ValueError):
                continue
            ident = (key, str(c))
            if ident not in seen:
                seen.add(ident)
                out.append((key, c))
    return out
