"""CLI commands for the identification stage (thin layer over the library)."""

from __future__ import annotations

import click  # noqa: F401

COMMANDS: list = []
