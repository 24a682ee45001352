"""Shipping export: small, weights-only loadable, same network; `ugp train` end to end."""

from __future__ import annotations

import pytest
import torch

from helpers.train_dataset import PAIR_DISTANCE, tiny_config, write_tiny_dataset
from ugp_core.cli import main
from ugp_core.config import get_config
from ugp_core.model import cloud_tensors
from ugp_core.preprocess import preprocess_cloud
from ugp_core.train import (
    MAX_SHIPPED_BYTES,
    PairSubset,
    TrainConfig,
    Trainer,
    export_weights,
    load_checkpoint,
    load_model,
    load_weights,
    open_split_pairs,
)
from ugp_core.train.run_log import read_run_log

pytestmark = pytest.mark.torch


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return write_tiny_dataset(tmp_path_factory.mktemp("tiny") / "data")


def _checkpointed_trainer(run_dir, root, config):
    train = open_split_pairs(root, "train", PAIR_DISTANCE)
    val = PairSubset(open_split_pairs(root, "val", PAIR_DISTANCE), 1)
    trainer = Trainer(config, TrainConfig(), run_dir, train, val, show_progress=False)
    trainer.save()
    return trainer


def test_export_is_small_loadable_and_the_same_network(tmp_path, root):
    trainer = _checkpointed_trainer(tmp_path / "run", root, tiny_config())
    out = tmp_path / "ugp_tiny.pt"
    summary = export_weights(tmp_path / "run" / "last.pt", out)
    package = load_weights(out)  # weights_only=True: no pickled code in a shipped file
    assert package["ugp_config"] == tiny_config().to_dict()
    assert summary["num_parameters"] == sum(p.numel() for p in trainer.model.parameters())
    assert out.stat().st_size < (tmp_path / "run" / "last.pt").stat().st_size
    model = load_model(out)
    cloud = cloud_tensors(preprocess_cloud(trainer.val_pairs[0].source, tiny_config().preprocess))
    trainer.model.eval()
    with torch.no_grad():
        expected = trainer.model.encode_pair(cloud, cloud)
        actual = model.encode_pair(cloud, cloud)
    for a, b in zip(expected, actual, strict=True):
        assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


def test_compact_fits_the_limit_and_paper_is_refused(tmp_path, root):
    _checkpointed_trainer(tmp_path / "compact", root, get_config("compact"))
    export_weights(tmp_path / "compact" / "last.pt", tmp_path / "compact.pt")
    assert (tmp_path / "compact.pt").stat().st_size <= MAX_SHIPPED_BYTES
    # The paper widths (~27 M fp32 parameters, > 100 MB) cannot ship: nothing is written.
    _checkpointed_trainer(tmp_path / "paper", root, get_config("paper"))
    with pytest.raises(ValueError, match="over the 20 MiB limit"):
        export_weights(tmp_path / "paper" / "last.pt", tmp_path / "paper.pt")
    assert not list(tmp_path.glob("paper.pt*"))


def test_cli_trains_resumes_and_exports(tmp_path, root):
    run = tmp_path / "run"
    common = ["--val-pairs", "1", "--num-workers", "1", "--threads", "1", "--no-progress"]
    assert (
        main(
            [
                "train",
                "--config",
                "compact",
                "--data",
                str(root),
                "--out",
                str(run),
                "--distance",
                str(PAIR_DISTANCE),
                "--max-iterations",
                "2",
                *common,
            ]
        )
        == 0
    )
    assert main(["train", "--out", str(run), "--resume", "--max-iterations", "3", *common]) == 0
    checkpoint = load_checkpoint(run / "last.pt")
    assert checkpoint["iteration"] == 3 and checkpoint["ugp_config"]["name"] == "compact"
    assert checkpoint["train_config"]["pair_distance"] == PAIR_DISTANCE
    events = [r["message"] for r in read_run_log(run / "log.jsonl") if r["kind"] == "event"]
    assert events == ["start", "finish", "resume", "finish"]
    out = tmp_path / "ugp_compact.pt"
    assert main(["train", "--export-weights", str(run / "best.pt"), str(out)]) == 0
    assert load_weights(out)["summary"]["best_validation"]["num_pairs"] == 1


def test_cli_starts_a_run_from_weights_with_new_pyramid(tmp_path, root):
    trainer = _checkpointed_trainer(tmp_path / "first", root, get_config("compact"))
    weights = tmp_path / "first.pt"
    export_weights(tmp_path / "first" / "last.pt", weights)
    limits = [30, 31, 32, 33, 34]
    assert list(trainer.config.preprocess.pyramid.neighbor_limits) != limits
    run = tmp_path / "second"
    common = ["--val-pairs", "1", "--num-workers", "0", "--threads", "1", "--no-progress"]
    argv = ["train", "--config", "compact", "--data", str(root), "--out", str(run)]
    argv += ["--distance", str(PAIR_DISTANCE), "--init-weights", str(weights)]
    argv += ["--neighbor-limits", *map(str, limits), "--input-voxel-size", "0.45"]
    assert main([*argv, "--max-iterations", "1", *common]) == 0
    checkpoint = load_checkpoint(run / "last.pt")
    pyramid = checkpoint["ugp_config"]["preprocess"]["pyramid"]
    assert pyramid["neighbor_limits"] == limits and pyramid["input_voxel_size"] == 0.45
    # The rest of the config is the weights' own.
    expected = get_config("compact").to_dict()
    expected["preprocess"]["pyramid"].update(neighbor_limits=limits, input_voxel_size=0.45)
    assert checkpoint["ugp_config"] == expected
    # A resumed run keeps its pyramid: either option is refused there, and nothing is trained.
    resumed = ["train", "--out", str(run), "--resume"]
    assert main([*resumed, "--neighbor-limits", *map(str, limits)]) == 2
    assert main([*resumed, "--input-voxel-size", "0.4"]) == 2
    assert load_checkpoint(run / "last.pt")["iteration"] == 1
