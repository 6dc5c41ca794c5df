"""Shared fixtures. Every test runs under pytest-timeout (pyproject: 300 s) so a hang fails."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # tests/reference_matrices.py


@pytest.fixture(scope="session")
def model():
    from jaxvib.models import HOWITZER

    return HOWITZER


@pytest.fixture(scope="session")
def nominal(model):
    return dict(model.reference_parameters().values)
