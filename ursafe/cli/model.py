"""CLI commands for the model stage (thin layer over the library)."""

from __future__ import annotations

import click  # noqa: F401

COMMANDS: list = []
