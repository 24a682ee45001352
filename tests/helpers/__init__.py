"""Shared pieces of the tests (scenes, a fake registrar, live servers, guards). Holds no tests.

Test modules import them as `helpers.NAME`: pytest puts tests/ on sys.path (rootdir-relative
"prepend" import mode, tests/ has no __init__.py), and subprocesses get tests/ on PYTHONPATH.
"""
