"""Small functions and modules: no function over 120 lines, no module over 600.

Counted from the ``def`` line to the function's last line (its decorators aside), and
the whole file for a module; the generated model code (``ursafe/model/_generated_*``)
is exempt. A function or module that grows past these is split into named steps.
"""

from __future__ import annotations

import ast
from pathlib import Path

import ursafe

PACKAGE = Path(ursafe.__file__).parent
MAX_FUNCTION = 120
MAX_MODULE = 600


def _sources() -> list[Path]:
    return [p for p in sorted(PACKAGE.rglob("*.py")) if not p.name.startswith("_generated")]


def long_functions(files: list[Path], limit: int = MAX_FUNCTION) -> list[str]:
    out = []
    for f in files:
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = (node.end_lineno or node.lineno) - node.lineno + 1
                if n > limit:
                    out.append(f"{f.name}:{node.lineno} {node.name} ({n} lines)")
    return out


def long_modules(files: list[Path], limit: int = MAX_MODULE) -> list[str]:
    sizes = ((f, len(f.read_text().splitlines())) for f in files)
    return [f"{f.name} ({n} lines)" for f, n in sizes if n > limit]


def test_no_function_over_120_lines() -> None:
    assert not long_functions(_sources())


def test_no_module_over_600_lines() -> None:
    assert not long_modules(_sources())


def test_the_counts(tmp_path: Path) -> None:
    f = tmp_path / "m.py"
    body = "\n".join(f"    x{i} = {i}" for i in range(120))
    f.write_text(f"@decorator\ndef f():\n{body}\n\ndef g():\n    pass\n")
    # f: the def line and 120 statements = 121 lines (the decorator not counted)
    assert long_functions([f]) == ["m.py:2 f (121 lines)"]
    assert long_functions([f], 121) == []
    assert long_modules([f], 125) == [] and len(long_modules([f], 124)) == 1
