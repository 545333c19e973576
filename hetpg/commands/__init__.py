"""The user programs: ``hetpg-train``, ``hetpg-render``, ``hetpg-plot``, ``hetpg-reproduce``
(console commands after ``pip install``; ``scripts/*.py`` are thin wrappers around the same
``main`` functions).

This package is an entry point, so importing it configures the process before numpy, mujoco or
matplotlib are imported (``hetpg.runtime.configure``: one BLAS thread, EGL without a display,
the Agg backend; each a default the user's own setting overrides).
"""

from hetpg import runtime

runtime.configure()
