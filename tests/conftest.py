"""Shared fixtures. Every test runs under pytest-timeout (pyproject: 300 s) so a hang fails."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # tests/reference_matrices.py


def pytest_configure(config):
    """A compile cache of the test session's own (never the user's: ``JAXVIB_CACHE_DIR``
    reaches the CLI subprocesses too), then jaxvib's JAX settings before any test computes:
    tests call the evaluators directly, below the entry points that configure."""
    import tempfile

    config._jaxvib_cache = tempfile.TemporaryDirectory(prefix="jaxvib-test-cache-")
    os.environ["JAXVIB_CACHE_DIR"] = config._jaxvib_cache.name
    import jaxvib

    jaxvib.configure()


def pytest_unconfigure(config):
    cache = getattr(config, "_jaxvib_cache", None)
    if cache is not None:
        cache.cleanup()


@pytest.fixture(scope="session")
def model():
    from jaxvib.models import HOWITZER

    return HOWITZER


@pytest.fixture(scope="session")
def nominal(model):
    return dict(model.reference_parameters().values)
