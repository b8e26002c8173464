"""Atomic file output and small JSON/TOML helpers shared by every stage.

Every output that ursafe writes goes through :func:`atomic_path` or
:func:`write_json`: the content is written to a temporary file in the target
directory and renamed over the target only when complete, so an error or a
Ctrl-C never leaves a half-written file behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import tomllib
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError, UrsafeError

if TYPE_CHECKING:
    from ursafe.settings import Settings


class WriteError(UrsafeError):
    """An output that could not be written (disk full, file size limit, no permission):
    exit 4, naming the file; nothing half-written is left."""


def write_failure(exc: BaseException) -> str | None:
    """The reason of a failed write (an ``OSError``, or HDF5's report of one), else None."""
    if isinstance(exc, OSError):
        return exc.strerror or str(exc) or type(exc).__name__
    text = " ".join(str(exc).split())
    if isinstance(exc, RuntimeError) and "errno" in text:  # h5py: "... errno = 28, ..."
        import re

        m = re.search(r"error message = '([^']*)'", text)
        return m.group(1) if m else text
    return None


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it to ``path`` on success.

    On any exception (including KeyboardInterrupt) the temporary file is removed
    and ``path`` is left untouched. A write that fails for the system's reasons (a
    full disk, ``ulimit -f``, no permission: an ``OSError``, or HDF5's report of one)
    is a :class:`WriteError` naming ``path`` (exit 4).
    """
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        sfx = suffix if suffix is not None else target.suffix
        fd, tmp = tempfile.mkstemp(
            prefix=f".{target.name}.", suffix=sfx + ".tmp", dir=target.parent
        )
        os.close(fd)
    except OSError as exc:
        raise WriteError(
            f"{target}: cannot write it: {write_failure(exc)}; nothing was written"
        ) from None
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if tmp_path.exists():
            # mkstemp creates 0600; a result file gets the user's umask like any other
            os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, target)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        reason = write_failure(exc)
        named = getattr(exc, "filename", None)
        if reason is not None and (named is None or str(named) in (str(tmp_path), str(target))):
            raise WriteError(
                f"{target}: cannot write it: {reason} (disk full, file size limit or no"
                " permission?); nothing was written"
            ) from None
        raise


def _umask() -> int:
    """The process's umask (read without changing it for longer than one call)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a fresh folder next to ``path``; move it into place as ``path`` on success.

    A multi-stage run (``identify``, ``run``, ``reproduce``) builds its whole output
    folder here, so an error or a Ctrl-C leaves an earlier result at ``path``
    untouched and no half-made folder behind. An existing ``path`` is replaced as a
    whole when the run succeeds (its files not written by the new run are gone:
    the folder holds one run's results, never a mix of two).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".partial", dir=target.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        yield tmp
        old = None
        if target.exists():
            old = target.with_name(f".{target.name}.old-{os.getpid()}")
            os.replace(target, old)
        os.replace(tmp, target)
        if old is not None:
            import shutil

            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
        raise


def relocate(obj: Any, old: Path, new: Path) -> Any:
    """``obj`` with every :class:`~pathlib.Path` under ``old`` moved under ``new``.

    Walks dataclasses, dicts, lists and tuples (used after :func:`atomic_dir` has moved
    a run's folder into place, so the result points at the final files).
    """
    import dataclasses

    if isinstance(obj, Path):
        try:
            return new / obj.relative_to(old)
        except ValueError:
            return obj
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        changes = {
            f.name: relocate(getattr(obj, f.name), old, new) for f in dataclasses.fields(obj)
        }
        return dataclasses.replace(obj, **changes)
    if isinstance(obj, dict):
        return {k: relocate(v, old, new) for k, v in obj.items()}
    if isinstance(obj, list):
        return [relocate(v, old, new) for v in obj]
    if isinstance(obj, tuple):
        return tuple(relocate(v, old, new) for v in obj)
    return obj


def staged(func: Any) -> Any:
    """Decorate a multi-stage run ``func(settings, outdir, ...)``: all or nothing.

    The run writes into a fresh folder beside ``outdir`` (:func:`atomic_dir`) that
    replaces ``outdir`` only when the run succeeds; its result's paths are moved
    along (:func:`relocate`). Nested staged runs (``run`` calling ``identify``) work:
    the inner one is moved into the outer one's folder. Before anything is written,
    an ``outdir`` that contains (or is) an input -- ``data_dir``, a file or folder a
    value of the settings (:class:`~ursafe.settings.Settings` or a config mapping)
    names -- is refused (:func:`ursafe.outputs.check_outputs`, exit 4).
    """
    import functools
    import inspect

    sig = inspect.signature(func)

    @functools.wraps(func)
    def wrapper(
        settings: Settings | Mapping[str, Any] | None,
        outdir: str | os.PathLike[str],
        *args: Any,
        **kwargs: Any,
    ) -> Any:
        import ursafe.settings as us
        from ursafe.outputs import check_outputs, config_inputs

        final = Path(outdir)
        try:
            bound = sig.bind_partial(settings, outdir, *args, **kwargs)
            data_dir = bound.arguments.get("data_dir")
        except TypeError:
            data_dir = None
        ins: list[tuple[str, Any]] = [("data_dir", data_dir)] if data_dir else []
        if isinstance(settings, us.Settings | Mapping):
            # the run's own settings are passed on as given (it converts a mapping)
            ins += config_inputs(us.as_settings(settings), [data_dir], expand_vars=False)
        # the folder is replaced as a whole: no input may be inside it (ursafe.outputs)
        check_outputs([("outdir", final)], ins, replaces_folder=True)
        with atomic_dir(final) as tmp:
            result = func(settings, tmp, *args, **kwargs)
        return relocate(result, tmp, final)

    return wrapper


def _to_jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_json(path: str | os.PathLike[str], data: Any) -> None:
    """Write ``data`` (NumPy arrays allowed) as indented JSON, atomically."""
    text = json.dumps(_to_jsonable(data), indent=2, sort_keys=False) + "\n"
    write_text(path, text)


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write text atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


@contextlib.contextmanager
def malformed_as_input_error(path: str | os.PathLike[str], what: str) -> Iterator[None]:
    """Parse a file inside: a ``TypeError``, ``KeyError``, ``AttributeError`` or
    ``IndexError`` raised while reading it is an :class:`InputError` naming the file
    (malformed input exits 4, not 5)."""
    try:
        yield
    except (TypeError, KeyError, AttributeError, IndexError) as exc:
        text = " ".join(str(exc).split())
        raise InputError(f"{path}: malformed {what} ({type(exc).__name__}: {text[:200]})") from None


def read_json(path: str | os.PathLike[str], what: str = "JSON file") -> Any:
    """Read a JSON file, raising :class:`InputError` naming the file on failure."""
    p = Path(path)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{p}: {what} not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: not a valid {what} ({exc})") from None


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a TOML config, raising :class:`InputError` naming the file on failure."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(f"{p}: config file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: malformed TOML ({exc})") from None
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a UTF-8 text file (a TOML config must be UTF-8)") from None
    except IsADirectoryError:
        raise InputError(f"{p}: is a directory, not a config file") from None
