"""Skips that CI turns into failures. Holds no tests.

On a developer's machine a test whose prerequisite is missing (an optional extra, the committed
model, git history) skips with the reason. Under CI (CI=true, as `.ci/run` runs) the same test
fails instead: there every prerequisite is installed, so a missing one is a broken setup.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
from types import ModuleType

import pytest

IN_CI = os.environ.get("CI", "").lower() == "true"


def skip_outside_ci(reason: str) -> None:
    """Skip the test (or the module, at import time) outside CI; fail it under CI."""
    if IN_CI:
        pytest.fail(
            f"{reason} (CI=true: a missing prerequisite is a failure, not a skip)", pytrace=False
        )
    pytest.skip(reason, allow_module_level=True)


def require_module(name: str) -> ModuleType:
    """The imported module `name`, or skip_outside_ci when it is not installed."""
    if importlib.util.find_spec(name) is None:
        skip_outside_ci(f"needs the {name!r} package")
    return importlib.import_module(name)
