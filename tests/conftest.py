"""Shared test fixtures: paths to the real UR10e data (skipped when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("URSAFE_SHARED", ROOT.parent / "shared"))
REAL_DATA = SHARED / "data" / "ur10e-real"
REFERENCE = SHARED / "reference" / "ur10e"


@pytest.fixture(scope="session")
def real_data() -> Path:
    """Folder of the real UR10e logs; the test is skipped when it is absent."""
    if not REAL_DATA.is_dir():
        pytest.skip(f"real UR10e logs not found at {REAL_DATA}")
    return REAL_DATA


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    if not REFERENCE.is_dir():
        pytest.skip(f"UR10e reference files not found at {REFERENCE}")
    return REFERENCE


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
