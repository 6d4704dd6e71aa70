"""Fixtures of the mavlink tests; the helpers themselves live in mavlink_testlib.py (importable by name)."""
from mavlink_testlib import sim_factory, session_factory  # noqa: F401
