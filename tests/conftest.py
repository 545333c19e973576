"""Test-session settings.

OpenBLAS's threads fight over this project's 2-core machines: a GP evidence evaluation at n = 800
is 2.4x slower with 2 threads than with 1 (scripts/bench.py), and the test suite ~15x slower while
another process holds the other core. One BLAS thread unless the caller chose otherwise; this must
run before numpy is first imported, which conftest.py does.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
