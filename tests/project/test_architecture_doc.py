"""docs/architecture.md stays true to the code it describes.

Every file path and every ``ursafe.x.y`` name on the page exists, every top-level
package and module of ``ursafe/`` is on it, the names of its package table are the
packages' own, the imports that point up the pipeline are the ones it lists, and
``tests/`` is laid out as its "Tests" section says.
"""

from __future__ import annotations

import ast
import functools
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "architecture.md"
TEXT = DOC.read_text(encoding="utf-8")

#: the pipeline's stages, in order (an import from an earlier stage into a later one
#: points up the pipeline)
PIPELINE = [
    "model",
    "trajectory",
    "experiment",
    "processing",
    "estimation",
    "validation",
    "observers",
    "detection",
]
#: placeholders the page uses in file names (``ARM``, ``NAME``, ``<module>``)
PLACEHOLDERS = re.compile(r"\b(ARM|NAME)\b|<\w+>")

DOTTED = re.compile(r"\bursafe(?:\.[A-Za-z_]\w*)+")
PATH = re.compile(r"`((?:ursafe|tests|configs|docs|trajectories)/[^`\s]*)`")
LINK = re.compile(r"\]\(([^)#\s]+\.md)(?:#[^)]*)?\)")


def resolve(name: str) -> object:
    """Import the longest module prefix of ``name``, then get the rest as attributes."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:k]))
        except ModuleNotFoundError:
            continue
        for attr in parts[k:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(name)


@pytest.mark.parametrize("name", sorted(set(DOTTED.findall(TEXT))))
def test_every_dotted_name_exists(name: str) -> None:
    try:
        resolve(name)
    except (ImportError, AttributeError) as exc:
        pytest.fail(f"docs/architecture.md names {name}, which does not exist: {exc}")


@pytest.mark.parametrize("path", sorted(set(PATH.findall(TEXT))))
def test_every_path_exists(path: str) -> None:
    pattern = PLACEHOLDERS.sub("*", path.rstrip("/"))
    if "*" in pattern:
        assert list(ROOT.glob(pattern)), f"no file matches {path}"
    else:
        assert (ROOT / pattern).exists(), f"docs/architecture.md names {path}: missing"


def test_links_resolve() -> None:
    links = LINK.findall(TEXT)
    assert links
    missing = [x for x in links if not (DOC.parent / x).is_file()]
    assert not missing, missing


def top_level() -> list[str]:
    """The packages and modules directly under ``ursafe/`` (not the generated code)."""
    pkg = ROOT / "ursafe"
    names = {p.name for p in pkg.iterdir() if p.is_dir() and any(p.glob("*.py"))}
    names |= {p.stem for p in pkg.glob("*.py") if p.stem != "__init__"}
    return sorted(names)


@pytest.mark.parametrize("name", top_level())
def test_every_top_level_package_is_mentioned(name: str) -> None:
    assert re.search(rf"`ursafe\.{name}\b", TEXT), f"ursafe.{name} is not on the page"


def table_rows() -> list[tuple[list[str], list[str]]]:
    """(packages, names) of each row of the package table."""
    section = TEXT.split("## Packages", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or not cells[0].startswith("`ursafe."):
            continue
        packages = re.findall(r"`(ursafe[\w.]*)`", cells[0])
        names = [n for n in re.findall(r"`([^`]+)`", cells[2]) if " " not in n]
        rows.append((packages, names))
    return rows


def test_table_names_belong_to_their_package() -> None:
    rows = table_rows()
    assert len(rows) >= len(PIPELINE)
    bad = []
    for packages, names in rows:
        modules = [importlib.import_module(p) for p in packages]
        for n in names:
            if n.startswith("ursafe."):
                continue  # checked by test_every_dotted_name_exists
            if not any(hasattr(m, n) for m in modules):
                bad.append(f"{n} not in {', '.join(packages)}")
    assert not bad, bad


@functools.cache
def upward_imports() -> dict[str, set[str]]:
    """file -> the later stages it imports, for every import pointing up the pipeline
    (the packages beside it, ``ursafe.config``'s check included). Every module is
    parsed, the generated model code too: scanned once, for the two tests below."""
    found: dict[str, set[str]] = {}
    for f in sorted((ROOT / "ursafe").rglob("*.py")):
        rel = f.relative_to(ROOT / "ursafe").parts
        src = rel[0] if len(rel) > 1 else rel[0][:-3]
        if src in ("cli", "workflows", "live", "fleet", "testing"):
            continue  # above or beside the pipeline: they may import any stage
        rank = PIPELINE.index(src) if src in PIPELINE else -1
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                modules = [node.module]
            elif isinstance(node, ast.Import):
                modules = [a.name for a in node.names]
            else:
                continue
            for m in modules:
                parts = m.split(".")
                if parts[0] != "ursafe" or len(parts) < 2:
                    continue
                target = parts[1]
                if target in ("cli", "workflows", "live", "fleet"):
                    found.setdefault(str(f.relative_to(ROOT)), set()).add(target)
                elif target in PIPELINE and PIPELINE.index(target) > rank and target != src:
                    found.setdefault(str(f.relative_to(ROOT)), set()).add(target)
    return found


def test_upward_imports_are_the_listed_ones() -> None:
    """A new import up the pipeline (or into the CLI, workflows, live, fleet) must be
    listed under "Upward imports" -- or removed."""
    section = TEXT.split("### Upward imports", 1)[1].split("\n## ", 1)[0]
    found = upward_imports()
    assert found, "the scan finds nothing: is it still looking at the right files?"
    unlisted = {f: sorted(t) for f, t in found.items() if f"`{f}`" not in section}
    assert not unlisted, f"upward imports not in docs/architecture.md: {unlisted}"
    listed = set(re.findall(r"`(ursafe/[\w/]+\.py)`", section))
    stale = sorted(listed - set(found))
    assert not stale, f"listed as upward imports but no longer are: {stale}"


def test_upward_imports_wait_until_called() -> None:
    """The page says every upward import is inside a function: none runs at import time."""
    at_import = []
    for f, targets in upward_imports().items():
        tree = ast.parse((ROOT / f).read_text(encoding="utf-8"))
        for node in tree.body:
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                parts = node.module.split(".")
                if len(parts) > 1 and parts[1] in targets:
                    at_import.append(f"{f}:{node.lineno}: {node.module}")
    assert not at_import, at_import


def test_tests_mirror_the_package() -> None:
    """The page's "Tests": a test file is ``tests/<package>/test_*.py`` for a package of
    ``ursafe/`` (or a subpackage, in the same folders) or ``tests/project/test_*.py``, or
    ``tests/test_<module>.py`` for a top-level module; every folder has an ``__init__.py``."""
    tests = ROOT / "tests"
    modules = {p.stem for p in (ROOT / "ursafe").glob("*.py") if p.stem != "__init__"}
    misplaced, no_init = [], []
    for f in sorted(tests.rglob("test_*.py")):
        rel = f.relative_to(tests).parts
        if len(rel) == 1:
            ok = f.stem.removeprefix("test_") in modules
        elif rel[0] == "project":
            ok = len(rel) == 2
        else:
            ok = (ROOT / "ursafe" / Path(*rel[:-1])).is_dir()
        if not ok:
            misplaced.append(str(f.relative_to(ROOT)))
        no_init += [
            str(d.relative_to(ROOT))
            for d in [tests, *f.parents]
            if d.is_relative_to(tests) and not (d / "__init__.py").is_file()
        ]
    assert "## Tests" in TEXT
    assert not misplaced, f"not where docs/architecture.md's 'Tests' puts them: {misplaced}"
    assert not no_init, f"test folders without __init__.py: {sorted(set(no_init))}"
