"""Shared fixtures: the lab's data folder (tests needing it are skipped when it is absent) and a
fixed random seed for every test."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest

from etid import paths
from etid.errors import DataNotFoundError


@pytest.fixture(autouse=True)
def _fixed_seed() -> None:
    random.seed(20240523)
    np.random.seed(20240523)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    try:
        return paths.data_dir()
    except DataNotFoundError as exc:
        pytest.skip(f"lab data not available: {exc}")


@pytest.fixture(scope="session")
def data_layout(data_dir: Path):
    """The data folder's layout (etid's, or a clone of evtMod such as `etid data fetch`
    writes): ``data_layout.path(rel)`` is where the file named ``rel`` in etid's layout is."""
    from etid.data.layout import layout_of

    return layout_of(data_dir)


@pytest.fixture(scope="session")
def reference_dir(data_dir: Path) -> Path:
    try:
        return paths.reference_dir(data_dir)
    except DataNotFoundError as exc:
        pytest.skip(f"golden trajectories not available: {exc}")
