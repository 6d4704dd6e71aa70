"""Fixtures of the report tests; the helpers themselves live in report_testlib.py (importable by name)."""
from report_testlib import runs  # noqa: F401
