"""Shared fixtures: the repository root and the shared OptiOdom sample (the whole of it; two of
its sessions are bundled in datasets/optiodom-omni3/)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
#: ``../shared`` beside the checkout, as CI lays it; OMNICAL_SHARED overrides.
SHARED = Path(os.environ.get("OMNICAL_SHARED", ROOT.parent / "shared"))
OPTIODOM = SHARED / "datasets" / "optiodom-omni3"


@pytest.fixture(scope="session")
def optiodom_dir() -> Path:
    """The OptiOdom omni3 sample folder; the tests that need it fail loudly if it is absent."""
    if not OPTIODOM.is_dir():
        pytest.fail(f"the shared OptiOdom sample is missing at {OPTIODOM}")
    return OPTIODOM


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator: every random test is reproducible."""
    return np.random.default_rng(20261212)
