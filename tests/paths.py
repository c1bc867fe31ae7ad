"""The repository's paths, defined once for the whole suite: conftest.py's
fixtures return them, and a module that needs one at import time (a
parametrize table, a module helper) imports it from here."""

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
PACKAGE = REPO_ROOT / "drakesync"
DIAGRAMS = REPO_ROOT / "diagrams"          # the shipped scenarios
PAPER = DIAGRAMS / "paper.yaml"            # the paper's scenario (section 5, Table 1)
RING5 = DIAGRAMS / "ring5.yaml"
BENCHMARKS = REPO_ROOT / "benchmarks"
TEST_MODELS = REPO_ROOT / "tests" / "models"   # arm models only the tests use
