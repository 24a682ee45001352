"""Files installed with the package: the bundled model and a sample pair.

They are package data, so a non-editable `pip install` carries them and these paths resolve in
site-packages as well as in a checkout:

    bundled_model_path()   ugp_compact.onnx, the model `ugp serve` and `ugp register` default to
    sample_pair()          SamplePair(source, target, transform): two simulated OS1-64 scans 10 m
                           apart (KITTI .bin) and the true (4, 4) source -> target transform
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import numpy as np

BUNDLED_MODEL_NAME = "ugp_compact.onnx"


def _asset(*parts: str) -> Path:
    # setuptools installs package data as plain files, so the Traversable is a real path.
    return Path(str(files(__name__).joinpath(*parts)))


def bundled_model_path() -> Path:
    """The bundled ONNX encoder (may be absent in a checkout before the first export)."""
    return _asset(BUNDLED_MODEL_NAME)


@dataclass(frozen=True)
class SamplePair:
    """source, target: scan files; transform: (4, 4) float64 with target ~= transform @ source."""

    source: Path
    target: Path
    transform: np.ndarray
    description: str


def sample_pair() -> SamplePair:
    """The sample pair shipped for the README's examples, the web page and smoke tests."""
    meta = json.loads(_asset("sample", "pair.json").read_text())
    return SamplePair(
        source=_asset("sample", meta["source"]),
        target=_asset("sample", meta["target"]),
        transform=np.asarray(meta["transform"], dtype=np.float64),
        description=meta["description"],
    )
