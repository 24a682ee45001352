"""What a one-shot `ugp` process imports (issue 17): `ugp --help` imports no numerical library, and
`ugp register A B --json` none of the training, service or plotting stacks, so a user running one
registration from the shell does not pay their start-up (nor the interpreter's teardown). Each
case runs in a fresh interpreter and lists the top-level packages it ended with (sys.modules)."""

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
    "scipy",  # 0.27-0.29 s to import; the KD-trees are pykdtree's (ugp_core.geometry.kdtree)
)
NOT_ON_HELP_PATH = (*NOT_ON_REGISTER_PATH, "numpy", "pykdtree", "onnxruntime")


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
    output, packages = _json_printed_by(script)
    return output, set(packages)


def _json_printed_by(script: str):
    """The JSON value a fresh interpreter running `script` prints (its only output)."""
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout)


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
    assert {"numpy", "pykdtree", "onnxruntime"} <= packages  # the check sees the real imports
    assert packages.isdisjoint(NOT_ON_REGISTER_PATH), packages & set(NOT_ON_REGISTER_PATH)


def test_register_as_the_program_ends_without_the_interpreters_teardown(tmp_path):
    """`ugp register` run as the program (main() reading sys.argv) leaves as soon as its answer
    is written: atexit handlers do not run, and what it wrote arrives whole. Called with an
    argv list (as the tests do), main returns instead."""
    if not bundled_model_path().is_file():
        skip_outside_ci(f"no bundled model {bundled_model_path()}")
    missing = str(tmp_path / "missing.bin")
    script = (
        "import atexit, sys\n"
        "atexit.register(lambda: print('teardown ran'))\n"
        f"sys.argv = ['ugp', 'register', {missing!r}, {missing!r}]\n"
        "from ugp_core.cli import main\n"
        "main()\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.startswith("ugp register: ") and "missing.bin" in done.stderr
    assert "teardown ran" not in done.stdout
    returned = subprocess.run(
        [sys.executable, "-c", script.replace("main()", "sys.exit(main(sys.argv[1:]))")],
        capture_output=True,
        text=True,
    )
    assert returned.returncode == 2 and "teardown ran" in returned.stdout


def test_the_registrar_loads_numpys_lazy_modules_before_any_registration():
    """numpy.random (RANSAC) and numpy.ma (np.median) are imported by numpy on first use; the
    Registrar imports them while its onnxruntime session builds, so that a one-shot run does not
    pay them in the middle of its registration."""
    if not bundled_model_path().is_file():
        skip_outside_ci(f"no bundled model {bundled_model_path()}")
    script = (
        "import json, sys\n"
        "from ugp_core.pipeline.registrar import LAZY_NUMPY_MODULES, Registrar\n"
        "before = [m in sys.modules for m in LAZY_NUMPY_MODULES]\n"
        "Registrar()\n"
        "print(json.dumps([before, [m in sys.modules for m in LAZY_NUMPY_MODULES]]))\n"
    )
    before, after = _json_printed_by(script)
    assert not any(before) and all(after)
