"""How a batch or evaluation worker builds its registrar.

`RegistrarSpec` is a small picklable recipe: a Ray actor or a subprocess rebuilds the same
registrar from it instead of receiving a loaded model. What the built object must offer is
`ugp_core.pipeline.interfaces.ScanMatcher`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ugp_core.pipeline.interfaces import ScanMatcher


@dataclass(frozen=True)
class RegistrarSpec:
    """How to build a registrar: `factory` ("package.module:callable", called with no arguments)
    when given, else `ugp_core.pipeline.Registrar(model_path, num_threads)` (model_path None: the
    bundled model). Paths must be readable wherever the spec is built (every Ray node)."""

    model_path: str | None = None
    num_threads: int | None = None
    factory: str | None = None

    def build(self) -> ScanMatcher:
        if self.factory is not None:
            return resolve_factory(self.factory)()
        from ugp_core.pipeline import Registrar

        model_path = None if self.model_path is None else Path(self.model_path)
        return Registrar(model_path, num_threads=self.num_threads)


def resolve_factory(reference: str) -> Callable[[], ScanMatcher]:
    """ "package.module:callable" -> the callable. Raises ValueError for a malformed reference."""
    module_name, sep, attribute = reference.partition(":")
    if not sep or not module_name or not attribute:
        raise ValueError(f"registrar factory {reference!r}: expected 'package.module:callable'")
    target: Any = importlib.import_module(module_name)
    for part in attribute.split("."):
        target = getattr(target, part)
    if not callable(target):
        raise ValueError(f"registrar factory {reference!r} is not callable")
    return target
