"""Test-session settings: the process defaults every entry point sets (hetpg.runtime).

They must be set before numpy, mujoco or matplotlib is first imported, which conftest.py is.
"""

from hetpg import runtime

runtime.configure()
