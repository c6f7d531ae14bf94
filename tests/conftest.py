"""Shared fixtures: where the ../shared data set is, and skipping when it is absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def shared_root() -> Path:
    """The shared data folder: $MUSCLEMOTION_SHARED, else ../shared beside the repo root."""
    env = os.environ.get("MUSCLEMOTION_SHARED")
    return Path(env) if env else REPO_ROOT.parent / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """``shared/data`` folder; skips the test (saying why) when it is not there."""
    data = shared_root() / "data"
    if not data.is_dir():
        pytest.skip(f"shared data set not found at {data} (set MUSCLEMOTION_SHARED)")
    return data


@pytest.fixture(scope="session")
def asfamc_dir(shared_dir: Path) -> Path:
    """``shared/data/asfamc``."""
    d = shared_dir / "asfamc"
    if not d.is_dir():
        pytest.skip(f"{d} not found")
    return d


@pytest.fixture(scope="session")
def anatomy_dir(shared_dir: Path) -> Path:
    """``shared/data/anatomy``."""
    d = shared_dir / "anatomy"
    if not d.is_dir():
        pytest.skip(f"{d} not found")
    return d


def skip_unless_required(reason: str, env: str) -> None:
    """Skip with ``reason`` -- or fail, when the environment variable ``env`` is ``1``
    (CI sets it where it installed the optional tool, so a silent skip cannot pass)."""
    if os.environ.get(env) == "1":
        pytest.fail(f"{reason} (and {env}=1 says it must be there)")
    pytest.skip(reason)
