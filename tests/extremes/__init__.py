"""Extreme inputs for the numerical core and the two-phase model (issue #7, docs/EXTREMES.md).

A package (``extremes``) so that its module names cannot clash with tests/test_*.py and so that
pytest puts tests/ on sys.path, where tests/conftest.py's helpers are imported from.
"""
