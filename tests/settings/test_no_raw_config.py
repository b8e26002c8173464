"""Below the settings classes no function receives the raw config mapping.

The config is read once (:func:`ursafe.config.load_config`), turned into
:class:`ursafe.settings.Settings` and passed down: a stage receives ``Settings`` or its
section object, never ``cfg["section"]`` as a dict read with ``.get(key, literal)``
(defaults in several places). This test reads every function signature of the package:

* a parameter named like a config (``cfg``, ``config``, ``section``, ...) or like a
  section (``processing``, ``estimation``, ...) must be annotated with a settings type
  (``Settings`` or a ``*Section`` class), not a mapping or ``Any``;
* the one exception is a public entry point that accepts a mapping for scripts'
  convenience (annotated ``Settings | Mapping[...]``): it must convert it at once with
  ``as_settings``.

Beside the settings, by design, the modules that build them from the raw file:
``ursafe.config`` (reads and merges the TOML), ``ursafe.configcheck`` (checks the
user's file as written) and ``ursafe.settings``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import ursafe

PACKAGE = Path(ursafe.__file__).parent
EXEMPT_MODULES = {"config.py", "configcheck.py"}
EXEMPT_PACKAGES = {"settings"}
#: parameter names that hold a whole config or one of its tables
CONFIG_NAMES = {"cfg", "config", "conf", "section", "sec", "ec", "rc", "ident", "user_config"}
#: parameter names of a section's table (flagged when annotated as a mapping of str to Any)
SECTION_NAMES = {
    "simulation", "processing", "estimation", "identify", "detection", "drift", "isolation",
    "fleet", "live", "ros", "evaluate", "reproduce", "run", "observers", "thresholds_cfg",
}  # fmt: skip
SETTINGS_TYPES = ("Settings", "Section")


def _modules() -> list[Path]:
    out = []
    for f in sorted(PACKAGE.rglob("*.py")):
        rel = f.relative_to(PACKAGE)
        if f.name.startswith("_generated") or str(rel) in EXEMPT_MODULES:
            continue
        if rel.parts[0] in EXEMPT_PACKAGES:
            continue
        out.append(f)
    return out


def _mapping(ann: str) -> bool:
    return any(t in ann for t in ("dict[", "Mapping[", "Any", "dict")) or not ann


def _violations() -> list[str]:
    bad = []
    for f in _modules():
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            calls = {
                n.func.id if isinstance(n.func, ast.Name) else getattr(n.func, "attr", "")
                for n in ast.walk(node)
                if isinstance(n, ast.Call)
            }
            args = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
            for a in args:
                ann = ast.unparse(a.annotation) if a.annotation else ""
                if a.arg in CONFIG_NAMES:
                    if not _mapping(ann):
                        continue
                elif a.arg in SECTION_NAMES:
                    if "[str, Any]" not in ann:
                        continue  # e.g. observers: Mapping[str, Observer] (objects, not config)
                else:
                    continue
                if any(t in ann for t in SETTINGS_TYPES) and "as_settings" in calls:
                    continue  # a public entry point converting a script's mapping at once
                if any(t in ann for t in SETTINGS_TYPES) and not any(
                    t in ann for t in ("dict", "Mapping", "Any")
                ):
                    continue
                rel = f.relative_to(PACKAGE.parent)
                bad.append(f"{rel}:{node.lineno} {node.name}({a.arg}: {ann or 'unannotated'})")
    return bad


def test_no_function_below_the_settings_receives_the_raw_config() -> None:
    bad = _violations()
    assert not bad, "functions receiving a raw config mapping:\n" + "\n".join(bad)


def test_the_check_sees_a_raw_config_parameter(tmp_path, monkeypatch) -> None:
    """The check itself: a module with ``def f(cfg: dict[str, Any])`` is reported, one
    with ``def f(settings: Settings)`` or ``def f(processing: ProcessingSection)`` is not."""
    pkg = tmp_path / "ursafe"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text(
        "def f(cfg: dict[str, Any]) -> None: ...\n"
        "def g(settings: Settings, processing: ProcessingSection) -> None: ...\n"
        "def h(config: Settings | Mapping[str, Any]) -> None:\n    config = as_settings(config)\n"
        "def k(estimation: dict[str, Any]) -> None: ...\n"
        "def m(drift: Any, thresholds: dict[str, Any]) -> None: ...\n"
    )
    monkeypatch.setattr(__import__(__name__, fromlist=["x"]), "PACKAGE", pkg)
    found = _violations()
    assert [v.split(" ", 1)[1] for v in found] == [
        "f(cfg: dict[str, Any])",
        "k(estimation: dict[str, Any])",
    ]
