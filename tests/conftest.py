"""Suite-wide settings.

The analysis's eigenvalue problems and the exact engine's matrices are small
(≤ a few hundred rows): on a 2-core machine threaded BLAS only contends with
the simulations (measured 2-3x slower for tests/test_analysis.py), so the
suite runs BLAS on one thread.  Set before NumPy is first imported.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
