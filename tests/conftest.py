"""Suite-wide settings and the repository's paths.

The analysis's eigenvalue problems and the exact engine's matrices are small
(≤ a few hundred rows): on a 2-core machine threaded BLAS only contends with
the simulations (measured 2-3x slower for tests/test_analysis.py), so the
suite runs BLAS on one thread.  Set before NumPy is first imported.

Tests find files through these fixtures (or `Path(__file__)`), never
through the working directory: the suite passes from anywhere.
"""

import os
from pathlib import Path

import pytest

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def diagrams_dir() -> Path:
    """The shipped scenarios."""
    return REPO_ROOT / "diagrams"


@pytest.fixture(scope="session")
def paper_yaml(diagrams_dir) -> Path:
    """The paper's scenario (section 5, Table 1)."""
    return diagrams_dir / "paper.yaml"
