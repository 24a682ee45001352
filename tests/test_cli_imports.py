"""What a one-shot `ugp` process imports (issue 17): `ugp --help` imports no numerical library, and
`ugp register A B --json` none of the training, service or plotting stacks, so a user running one
registration from the shell does not pay their start-up. Each case runs in a fresh interpreter
and lists the top-level packages it ended with (sys.modules)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from helpers.ci_guard import skip_outside_ci
from ugp_core.assets import bundled_model_path, sample_pair

# Packages the register path has no use for: torch (training, export), the service stack, plots,
# the peers' libraries.
NOT_ON_REGISTER_PATH = (
    "torch",
    "fastapi",
    "starlette",
    "uvicorn",
    "pydantic",
    "matplotlib",
    "open3d",
    "kiss_matcher",
)
NOT_ON_HELP_PATH = (*NOT_ON_REGISTER_PATH, "numpy", "scipy", "onnxruntime")


def _imported_packages(argv: list[str]) -> tuple[str, set[str]]:
    """(stdout of ugp_core.cli.main(argv), top-level packages in sys.modules after it) from a
    fresh interpreter."""
    script = (
        "import contextlib, io, json, sys\n"
        "from ugp_core.cli import main\n"
        "out = io.StringIO()\n"
        "with contextlib.redirect_stdout(out):\n"
        "    try:\n"
        f"        main({argv!r})\n"
        "    except SystemExit:\n"
        "        pass\n"
        "print(json.dumps([out.getvalue(), sorted({m.split('.')[0] for m in sys.modules})]))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    )
    output, packages = json.loads(done.stdout)
    return output, set(packages)


@pytest.mark.parametrize("argv", [["--help"], ["register", "--help"], []])
def test_help_imports_no_numerical_library(argv):
    output, packages = _imported_packages(argv)
    assert "usage: ugp" in output
    assert packages.isdisjoint(NOT_ON_HELP_PATH), packages & set(NOT_ON_HELP_PATH)


def test_register_imports_only_what_it_uses():
    if not bundled_model_path().is_file():
        skip_outside_ci(f"no bundled model {bundled_model_path()}")
    pair = sample_pair()
    output, packages = _imported_packages(
        ["register", str(pair.source), str(pair.target), "--json"]
    )
    assert json.loads(output)["ok"] is True
    assert {"numpy", "scipy", "onnxruntime"} <= packages  # the check sees the real imports
    assert packages.isdisjoint(NOT_ON_REGISTER_PATH), packages & set(NOT_ON_REGISTER_PATH)
