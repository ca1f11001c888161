"""Shared fixtures. Parameters are frozen, so no test can mutate another's vehicle."""

from __future__ import annotations

import matplotlib
import pytest

matplotlib.use("Agg")

from quadx import QuadParams


@pytest.fixture(scope="session")
def crazyflie() -> QuadParams:
    return QuadParams.preset("crazyflie")


@pytest.fixture(scope="session")
def hummingbird() -> QuadParams:
    return QuadParams.preset("hummingbird")


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    """Every test session compiles into its own cache folder, never the user's."""
    monkeypatch.setenv("QUADX_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "quadx-cache"))
