"""Suite-wide settings and the repository's paths.

The analysis's eigenvalue problems and the exact engine's matrices are small
(≤ a few hundred rows): on a 2-core machine threaded BLAS only contends with
the simulations (measured 2-3x slower for tests/test_analysis.py), so the
suite runs BLAS on one thread.  Set before NumPy is first imported.

Tests find files through these fixtures (or, at import time, the constants
of tests/paths.py that the fixtures return), never through the working
directory: the suite passes from anywhere.
"""

import os
from pathlib import Path

import pytest

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from paths import DIAGRAMS, PAPER, REPO_ROOT


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def diagrams_dir() -> Path:
    """The shipped scenarios."""
    return DIAGRAMS


@pytest.fixture(scope="session")
def paper_yaml() -> Path:
    """The paper's scenario (section 5, Table 1)."""
    return PAPER


@pytest.fixture(scope="session")
def fmus(tmp_path_factory, paper_yaml) -> dict:
    """The paper scenario's Diagram FMUs, {2: FMI 2 path, 3: FMI 3 path},
    exported once for every FMU test (integrator accuracy 1e-4)."""
    pytest.importorskip("pythonfmu")
    pytest.importorskip("pythonfmu3")
    from drakesync.fmu.export import export_fmu
    folder = tmp_path_factory.mktemp("fmu")
    return {fmi: export_fmu(paper_yaml, folder / f"paper{fmi}.fmu", fmi=fmi,
                            overrides={"simulation.integrator.accuracy": 1e-4})
            for fmi in (2, 3)}


@pytest.fixture(scope="session")
def native_fmus(tmp_path_factory, paper_yaml) -> dict:
    """The paper scenario's native (self-contained C) FMUs, {2: FMI 2 path
    (exported through the command line), 3: FMI 3 path}, exported once."""
    import subprocess
    import sys

    from drakesync.fmu.export import export_fmu
    folder = tmp_path_factory.mktemp("native_fmu")
    run = subprocess.run([sys.executable, "-m", "drakesync.cli", "export-fmu", str(paper_yaml), "--native",
                          "-o", str(folder / "paper2.fmu")], capture_output=True, text=True, cwd=folder)
    assert run.returncode == 0, run.stderr
    assert "native C core" in run.stdout
    return {2: folder / "paper2.fmu", 3: export_fmu(paper_yaml, folder / "paper3.fmu", fmi=3, native=True)}
