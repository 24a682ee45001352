"""Test-session set-up: markers that need torch, one torch thread, host numerics variations.

Markers (registered in pyproject.toml):
    torch   the module needs torch (the train extra). Declare it as `pytestmark = pytest.mark.torch`
            (alone or in a list): without torch such a module is not imported; it becomes one
            torch-marked item that skips (fails under CI=true, see helpers/ci_guard.py), so
            `pytest -m "not torch"` collects and runs on an install without torch.
    slow    longer tests (training an overfit, simulation of whole sequences).

Process-wide numeric variations for the parity tests' host-independence check. `.ci/run` passes
as it is and also with any of these set (see README, "Numerics across hosts"):
    UGP_ORT_GRAPH_OPTIMIZATION   disable | basic | extended | all (read by OnnxEncoder)
    UGP_ORT_THREADS              onnxruntime intra-op threads where a caller sets none
    UGP_TORCH_THREADS            torch intra-op threads of the test process (applied here)
Each changes float reassociation the way another CPU's kernels do.
"""

from __future__ import annotations

import ast
import importlib.util
import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from helpers.ci_guard import skip_outside_ci

TORCH_INSTALLED = importlib.util.find_spec("torch") is not None


def pytest_configure(config: pytest.Config) -> None:
    threads = os.environ.get("UGP_TORCH_THREADS")
    if threads:
        import torch

        torch.set_num_threads(int(threads))


def declares_marker(module_path: Path, marker: str) -> bool:
    """Whether the module's top-level `pytestmark = ...` names `pytest.mark.<marker>`; read from
    its source, because a module that needs torch cannot be imported to ask."""
    tree = ast.parse(module_path.read_bytes(), filename=str(module_path))
    for statement in tree.body:
        if isinstance(statement, ast.Assign) and any(
            isinstance(target, ast.Name) and target.id == "pytestmark"
            for target in statement.targets
        ):
            return any(
                isinstance(node, ast.Attribute)
                and node.attr == marker
                and ast.unparse(node.value) == "pytest.mark"
                for node in ast.walk(statement.value)
            )
    return False


class NeedsTorch(pytest.File):
    """Stands in for a torch-marked test module when torch is not installed: one item, marked
    torch, so `-m "not torch"` deselects it (no skip, no CI failure) and a run that selects it
    reports the missing package."""

    def collect(self) -> Iterator[pytest.Item]:
        item = TorchMissing.from_parent(self, name=self.path.stem)
        item.add_marker(pytest.mark.torch)
        yield item


class TorchMissing(pytest.Item):
    def runtest(self) -> None:
        skip_outside_ci(f"{self.path.name} is marked torch: needs the 'torch' package")

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return self.path, None, f"{self.path.name} (needs torch)"


def pytest_pycollect_makemodule(module_path: Path, parent: pytest.Collector) -> pytest.File | None:
    if not TORCH_INSTALLED and declares_marker(module_path, "torch"):
        return NeedsTorch.from_parent(parent, path=module_path)
    return None  # pytest's own Module


@pytest.fixture(scope="module", autouse=True)
def single_torch_thread(request: pytest.FixtureRequest) -> Iterator[None]:
    """Modules marked torch run on one torch thread: on a shared 2-core machine intra-op threads
    competing with other processes are 6-25x slower than one (OpenMP spin-waiting). Module scope,
    so module-scoped fixtures (a model, its export) get it too."""
    if request.node.get_closest_marker("torch") is None:
        yield
        return
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
