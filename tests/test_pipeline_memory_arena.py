"""The encoder's optional CPU arena (issue 17): `ugp register` runs on it, everything else keeps
the arena-off sessions whose memory encoder_memory_estimate bounds, and both give one answer."""

from __future__ import annotations

import numpy as np
import pytest

from helpers.ci_guard import skip_outside_ci
from ugp_core.assets import bundled_model_path, sample_pair
from ugp_core.cli import main
from ugp_core.io import read_points
from ugp_core.pipeline import registrar as registrar_module
from ugp_core.pipeline.onnx_encoder import OnnxEncoder
from ugp_core.preprocess import preprocess_cloud


@pytest.fixture(scope="module")
def model_path():
    if not bundled_model_path().is_file():
        skip_outside_ci(f"no bundled model {bundled_model_path()}")
    return bundled_model_path()


def test_arena_is_opt_in_and_changes_no_output(model_path):
    plain = OnnxEncoder(model_path, num_threads=1)
    arena = OnnxEncoder(model_path, num_threads=1, memory_arena=True)
    plain_options = plain.session.get_session_options()
    arena_options = arena.session.get_session_options()
    assert not plain_options.enable_cpu_mem_arena and plain_options.enable_mem_pattern
    assert arena_options.enable_cpu_mem_arena and not arena_options.enable_mem_pattern
    inputs = preprocess_cloud(read_points(sample_pair().source), plain.metadata.config.preprocess)
    for _ in range(2):  # the second run reuses the arena the first one grew
        for expected, got in zip(plain.run(inputs), arena.run(inputs), strict=True):
            np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)


def test_register_command_runs_the_encoder_on_the_arena(monkeypatch, tmp_path, capsys):
    built = []

    def refusing_registrar(*args, **kwargs):
        built.append(kwargs)
        raise FileNotFoundError("no model here")

    monkeypatch.setattr(registrar_module, "Registrar", refusing_registrar)
    assert main(["register", str(tmp_path / "a.bin"), str(tmp_path / "b.bin")]) == 2
    assert built == [{"num_threads": None, "memory_arena": True}]
    assert "no model here" in capsys.readouterr().err
