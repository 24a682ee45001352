"""The training loop on a tiny dataset: outputs, exact resume, graceful stop, LR schedule."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest
import torch

from helpers.train_dataset import PAIR_DISTANCE, tiny_config, write_tiny_dataset
from ugp_core.train import PairSubset, TrainConfig, Trainer, load_checkpoint, open_split_pairs
from ugp_core.train.run_log import read_run_log
from ugp_core.train.samples import TrainingSteps

pytestmark = pytest.mark.torch

# One thread and no workers: deterministic, and robust on a shared 2-core machine.
BASE = TrainConfig(
    torch_threads=1,
    num_workers=0,
    val_pairs=1,
    log_every=1,
    val_every=1000,
    lr_decay_every=2,
    lr_decay=0.5,
)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = write_tiny_dataset(tmp_path_factory.mktemp("tiny") / "data")
    train = open_split_pairs(root, "train", PAIR_DISTANCE)
    val = PairSubset(open_split_pairs(root, "val", PAIR_DISTANCE), BASE.val_pairs)
    return train, val


def _train(run_dir, data, iterations, checkpoint=None, **changes):
    train, val = data
    trainer = Trainer(
        tiny_config(),
        BASE.replace(max_iterations=iterations, **changes),
        run_dir,
        train,
        val,
        {"root": "tiny"},
        checkpoint=checkpoint,
        show_progress=False,
    )
    return trainer, trainer.run()


def test_run_writes_log_checkpoints_and_curves(tmp_path, data):
    trainer, result = _train(tmp_path, data, 3, val_every=2)
    assert result.stopped_by == "max_iterations" and result.iteration == 3
    records = read_run_log(tmp_path / "log.jsonl")
    train = [r for r in records if r["kind"] == "train"]
    assert [r["iteration"] for r in train] == [1, 2, 3]
    assert all(np.isfinite(r["loss"]) and r["sec_per_it"] > 0 for r in train)
    # Validation at it 2 (val_every) and at the end (it 3 is not a multiple of val_every).
    val = [r for r in records if r["kind"] == "validation"]
    assert [r["iteration"] for r in val] == [2, 3]
    assert all(0.0 <= r["RR"] <= 1.0 and 0.0 <= r["IR"] <= 1.0 and r["num_pairs"] == 1 for r in val)
    last = load_checkpoint(tmp_path / "last.pt")
    assert last["iteration"] == 3 and last["scheduler"]["last_epoch"] == 3
    assert last["ugp_config"]["name"] == "tiny" and last["progress"]["wall_time_s"] > 0
    assert load_checkpoint(tmp_path / "best.pt")["iteration"] in (2, 3)
    # Every validation keeps its checkpoint, carrying the figures it was validated with.
    kept = sorted(p.name for p in (tmp_path / "validated").glob("*.pt"))
    assert kept == ["it_2.pt", "it_3.pt"]
    kept_2 = load_checkpoint(tmp_path / "validated" / "it_2.pt")
    assert kept_2["iteration"] == 2
    assert kept_2["progress"]["last_validation"]["RR"] == val[0]["RR"]
    # The first validation is the best so far: its candidate's summary must say so.
    assert kept_2["progress"]["best_validation"]["iteration"] == 2
    assert (tmp_path / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob("*.tmp"))
    # A second run must not clobber the first one.
    with pytest.raises(FileExistsError):
        _train(tmp_path, data, 1)


def test_resume_matches_uninterrupted_run(tmp_path, data):
    straight, _ = _train(tmp_path / "straight", data, 4)
    _train(tmp_path / "split", data, 2)
    resumed, result = _train(
        tmp_path / "split", data, 4, checkpoint=load_checkpoint(tmp_path / "split" / "last.pt")
    )
    assert result.iteration == 4
    for name, tensor in straight.model.state_dict().items():
        assert torch.equal(tensor, resumed.model.state_dict()[name]), name
    a, b = straight.optimizer.state_dict(), resumed.optimizer.state_dict()
    for key, state in a["state"].items():
        for field in ("step", "exp_avg", "exp_avg_sq"):
            assert torch.equal(state[field], b["state"][key][field]), (key, field)
    assert straight.scheduler.get_last_lr() == resumed.scheduler.get_last_lr() == [1e-4 * 0.5**2]

    # The resumed log reads as one run: each iteration once, same losses as the straight run.
    def losses(run):
        return [
            (r["iteration"], r["loss"])
            for r in read_run_log(tmp_path / run / "log.jsonl")
            if r["kind"] == "train"
        ]

    assert losses("split") == losses("straight")


def test_sigint_stops_after_the_step_and_checkpoints(tmp_path, data):
    train, val = data

    class InterruptingPairs:
        """Sends SIGINT to this process while the 2nd step's pair is being loaded."""

        def __len__(self):
            return len(train)

        def __getitem__(self, index):
            self.calls = getattr(self, "calls", 0) + 1
            if self.calls == 2:
                os.kill(os.getpid(), signal.SIGINT)
            return train[index]

    trainer = Trainer(
        tiny_config(),
        BASE.replace(max_iterations=10),
        tmp_path,
        InterruptingPairs(),
        val,
        checkpoint=None,
        show_progress=False,
    )
    # Whatever the disposition the suite started with (SIG_IGN under `nohup ... &`), the run
    # handles SIGINT itself and puts the previous handler back.
    before = signal.getsignal(signal.SIGINT)
    result = trainer.run()
    assert result.stopped_by == "SIGINT" and result.iteration == 2
    assert load_checkpoint(tmp_path / "last.pt")["iteration"] == 2
    finish = read_run_log(tmp_path / "log.jsonl")[-1]
    assert finish["message"] == "finish" and finish["stopped_by"] == "SIGINT"
    assert signal.getsignal(signal.SIGINT) is before


def test_non_finite_gradient_skips_the_update(tmp_path, data):
    train, val = data
    trainer = Trainer(tiny_config(), BASE, tmp_path, train, val, show_progress=False)
    batch = TrainingSteps(train, trainer.config, None, 0)[0].batch
    criterion = trainer.criterion

    def poisoned(output, batch):
        # Finite loss value, NaN gradient: d sqrt(u)/du = inf at u = 0, times 0.
        losses = criterion(output, batch)
        weight = next(trainer.model.parameters())
        losses["loss"] = losses["loss"] + 0.0 * torch.sqrt(weight.sum() - weight.sum().detach())
        return losses

    before = {k: v.clone() for k, v in trainer.model.state_dict().items()}
    trainer.criterion = poisoned
    values = trainer.train_step(batch)
    assert np.isfinite(values["loss"]) and not np.isfinite(values["grad_norm"])
    assert trainer.progress.skipped_steps == 1 and trainer.iteration == 1
    assert all(torch.equal(before[k], v) for k, v in trainer.model.state_dict().items())
    trainer.criterion = criterion
    assert np.isfinite(trainer.train_step(batch)["grad_norm"])
    assert not all(torch.equal(before[k], v) for k, v in trainer.model.state_dict().items())
