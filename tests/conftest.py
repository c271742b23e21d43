"""Shared fixtures. Tests run in strict mode (pipeline warnings raise) and find ../shared beside the repo."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"

pytest_plugins = ["tests.pg_cluster"]  # pg_cluster / pg_url: a throwaway PostgreSQL

os.environ.setdefault("HANDOVER_STUDIO_STRICT", "1")
if (SHARED / "models").is_dir():
    os.environ.setdefault("HANDOVER_STUDIO_MODELS", str(SHARED / "models"))


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """``../shared`` (papers, real data, model weights); skips the test when it is absent."""
    if not SHARED.is_dir():
        pytest.skip(f"needs ../shared beside the repository ({SHARED} not found)")
    return SHARED


@pytest.fixture(scope="session")
def models_dir(shared_dir: Path) -> Path:
    d = shared_dir / "models"
    if not (d / "yolox_nano.onnx").is_file():
        pytest.skip(f"needs the ONNX models in {d}")
    return d
