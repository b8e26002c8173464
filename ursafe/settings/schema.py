"""The JSON Schema of the config, for editors: ``python -m ursafe.settings.schema``.

Generated from the section classes (types, defaults, choices, ranges, documentation);
the committed copy is ``docs/config.schema.json`` (a test checks that it is current).
Editors that read JSON Schema for TOML (e.g. Taplo's ``#:schema`` directive, or the
Even Better TOML extension) then complete keys and flag wrong values while typing.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ursafe.config import PROJECT_DIR
from ursafe.settings.root import Settings

#: the committed schema
SCHEMA_PATH = PROJECT_DIR / "docs" / "config.schema.json"


def config_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a ursafe TOML config."""
    return Settings.json_schema()


def schema_text() -> str:
    """The schema as the committed file holds it (sorted keys, two-space indent)."""
    return json.dumps(config_schema(), indent=2, ensure_ascii=False) + "\n"


def main() -> None:
    """Print the schema (``python -m ursafe.settings.schema > docs/config.schema.json``)."""
    print(schema_text(), end="")


if __name__ == "__main__":
    main()

__all__ = ["SCHEMA_PATH", "config_schema", "schema_text", "Path"]
