"""The training loop: one pair per iteration, Adam + step LR, time-based checkpoints, validation.

Run directory (RUN_DIR):
    last.pt          latest checkpoint (every `checkpoint_minutes`, at the end, on Ctrl-C/SIGTERM)
    best.pt          checkpoint of the best validation RR so far (ties: higher IR)
    validated/it_N.pt  checkpoint of every validation: candidates to compare on other data
    log.jsonl        ugp_core.train.run_log records
    curves.png       loss + validation RR, rewritten at each validation
A run never overwrites another: a RUN_DIR with a last.pt must be resumed (its checkpoint restores
model, optimiser, schedule, RNG and progress, and the data stream is replayed from its iteration).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from ugp_core.config import UGPConfig
from ugp_core.data import RegistrationPair
from ugp_core.model import UGP, UGPLoss

from .checkpoint import (
    BEST_CHECKPOINT,
    CHECKPOINT_FORMAT,
    LAST_CHECKPOINT,
    VALIDATED_DIR,
    capture_rng_state,
    restore_rng_state,
    save_checkpoint,
)
from .curves import plot_training_curves
from .run_log import RunLog, read_run_log, truncate_run_log
from .samples import TrainingSteps, training_loader
from .settings import TrainConfig
from .stop_signals import StopRequest
from .validation_run import validate

LOG_FILE = "log.jsonl"
CURVES_FILE = "curves.png"


@dataclass
class Progress:
    """Plain-Python run state saved in the checkpoint (besides the torch state dicts)."""

    wall_time_s: float = 0.0  # training wall time over all sessions of the run
    best_validation: dict[str, Any] | None = None
    last_validation: dict[str, Any] | None = None
    skipped_steps: int = 0  # steps with a non-finite loss or gradient (no update applied)
    data: dict[str, Any] = field(default_factory=dict)  # where the pairs came from

    def is_better(self, validation: dict[str, Any]) -> bool:
        if self.best_validation is None:
            return True
        key = lambda v: (v["RR"], v.get("IR") or 0.0)  # noqa: E731
        return key(validation) > key(self.best_validation)


@dataclass
class TrainingResult:
    iteration: int
    progress: Progress
    stopped_by: str  # "max_iterations", "max_minutes" or the signal name
    run_dir: Path


def _finite_mean(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def _seed_everything(seed: int) -> None:
    import random

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class Trainer:
    """Owns the model, optimiser, schedule and run directory of one training run."""

    def __init__(
        self,
        config: UGPConfig,
        train_config: TrainConfig,
        run_dir: str | Path,
        train_pairs: Sequence[RegistrationPair],
        val_pairs: Sequence[RegistrationPair],
        data_info: dict[str, Any] | None = None,
        checkpoint: dict[str, Any] | None = None,
        show_progress: bool = True,
        initial_state: dict[str, torch.Tensor] | None = None,
    ) -> None:
        """config/train_config: a new run's settings; with `checkpoint` (a loaded last.pt) the run
        resumes and both come from the checkpoint instead (config may then be None).
        initial_state: a new run's starting weights (a state dict of `config`'s model)."""
        self.run_dir = Path(run_dir)
        self.last_path = self.run_dir / LAST_CHECKPOINT
        self.best_path = self.run_dir / BEST_CHECKPOINT
        self.validated_dir = self.run_dir / VALIDATED_DIR
        self.log_path = self.run_dir / LOG_FILE
        self.curves_path = self.run_dir / CURVES_FILE
        self.show_progress = show_progress
        if checkpoint is not None:
            config = UGPConfig.from_dict(checkpoint["ugp_config"])
            # The schedule and data stream come from the checkpoint; only the stop criteria and
            # the cadence of logging/validation/checkpoints may change between sessions.
            saved = TrainConfig.from_dict(checkpoint["train_config"])
            train_config = saved.replace(
                max_iterations=train_config.max_iterations,
                val_every=train_config.val_every,
                log_every=train_config.log_every,
                checkpoint_minutes=train_config.checkpoint_minutes,
                num_workers=train_config.num_workers,
                torch_threads=train_config.torch_threads,
            )
        elif self.last_path.exists():
            raise FileExistsError(
                f"{self.last_path} exists: resume it (--resume) or use a new RUN_DIR"
            )
        self.config = config
        self.train_config = train_config
        self.train_pairs = train_pairs
        self.val_pairs = val_pairs

        _seed_everything(train_config.seed)
        self.model = UGP(config)
        self.criterion = UGPLoss(config.loss)
        self.optimizer = torch.optim.Adam(
            self.model.parameters(),
            lr=train_config.learning_rate,
            weight_decay=train_config.weight_decay,
        )
        self.scheduler = torch.optim.lr_scheduler.StepLR(
            self.optimizer, step_size=train_config.lr_decay_every, gamma=train_config.lr_decay
        )
        self.iteration = 0
        self.progress = Progress(data=dict(data_info or {}))
        self._session_start: float | None = None  # monotonic start of the running session
        if checkpoint is not None:
            self._restore(checkpoint)
        elif initial_state is not None:
            self.model.load_state_dict(initial_state)
        # A run started from given weights validates them first: they are the baseline that
        # best.pt must beat.
        self._validate_first = checkpoint is None and initial_state is not None

    # -- checkpoints -------------------------------------------------------------------------
    def _restore(self, checkpoint: dict[str, Any]) -> None:
        self.model.load_state_dict(checkpoint["model"])
        self.optimizer.load_state_dict(checkpoint["optimizer"])
        self.scheduler.load_state_dict(checkpoint["scheduler"])
        restore_rng_state(checkpoint["rng"])
        self.iteration = int(checkpoint["iteration"])
        self.progress = Progress(**checkpoint["progress"])

    def checkpoint(self) -> dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT,
            "iteration": self.iteration,
            "model": self.model.state_dict(),
            "num_parameters": sum(p.numel() for p in self.model.parameters()),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "ugp_config": self.config.to_dict(),
            "train_config": self.train_config.to_dict(),
            "rng": capture_rng_state(),
            "progress": {**vars(self.progress), "wall_time_s": self.wall_time_s()},
        }

    def wall_time_s(self) -> float:
        """Training wall time of the run so far, all sessions together."""
        running = 0.0 if self._session_start is None else time.monotonic() - self._session_start
        return self.progress.wall_time_s + running

    def save(self, path: Path | None = None) -> Path:
        return save_checkpoint(path or self.last_path, self.checkpoint())

    # -- one step ----------------------------------------------------------------------------
    def train_step(self, batch) -> dict[str, float]:
        """Forward, backward and update on one PairBatch; returns the loss terms and the gradient
        norm as floats.

        A non-finite loss or gradient skips the update (counted in progress.skipped_steps) so one
        degenerate pair or numerical blow-up cannot poison the weights and Adam moments; the
        schedule still advances so that iteration numbers keep meaning the same LR everywhere.
        """
        self.model.train()
        losses = self.criterion(self.model(batch), batch)
        self.optimizer.zero_grad(set_to_none=True)
        grad_norm = torch.tensor(float("nan"))
        if torch.isfinite(losses["loss"]):
            losses["loss"].backward()
            grads = [p.grad for p in self.model.parameters() if p.grad is not None]
            grad_norm = torch.nn.utils.get_total_norm(grads)
        if torch.isfinite(grad_norm):
            self.optimizer.step()
        else:
            self.progress.skipped_steps += 1
        self.scheduler.step()
        self.iteration += 1
        values = {name: float(value.detach()) for name, value in losses.items()}
        values["grad_norm"] = float(grad_norm)
        return values

    # -- the loop ----------------------------------------------------------------------------
    def run(self, max_minutes: float | None = None) -> TrainingResult:
        """Train until max_iterations, `max_minutes` of this session, or Ctrl-C/SIGTERM; always
        ends with a checkpoint (and a validation, unless stopped by a signal)."""
        tc = self.train_config
        self.run_dir.mkdir(parents=True, exist_ok=True)
        records = truncate_run_log(self.log_path, self.iteration)
        log = RunLog(self.log_path)
        log.write(
            "event",
            self.iteration,
            message="resume" if self.iteration > 0 else "start",
            num_train_pairs=len(self.train_pairs),
            num_val_pairs=len(self.val_pairs),
            ugp_config=self.config.name,
            train_config=tc.to_dict(),
        )
        steps = TrainingSteps(self.train_pairs, self.config, tc.augmentation, tc.seed)
        batches = iter(training_loader(steps, self.iteration, tc.max_iterations, tc.num_workers))
        bar = tqdm(
            total=tc.max_iterations,
            initial=self.iteration,
            disable=not self.show_progress,
            dynamic_ncols=True,
            mininterval=1.0,
            smoothing=0.05,
            desc=f"train {self.config.name}",
        )
        previous_threads = torch.get_num_threads()
        torch.set_num_threads(tc.torch_threads)
        self._session_start = last_save = time.monotonic()
        deadline = None if max_minutes is None else self._session_start + 60.0 * max_minutes
        window: list[dict[str, float]] = []
        stopped_by = "exception"  # until a stop criterion says otherwise
        loss_ema = None
        with StopRequest() as stop:
            try:
                if self._validate_first:
                    records.append(self._validate(log, bar))
                    self._validate_first = False
                while True:
                    fetch_start = time.monotonic()
                    step = next(batches, None)
                    if step is None:
                        stopped_by = "max_iterations"
                        break
                    step_start = time.monotonic()
                    losses = self.train_step(step.batch)
                    # data_wait_s > 0 means the workers do not keep up with the model.
                    losses["data_wait_s"] = step_start - fetch_start
                    losses["step_s"] = time.monotonic() - step_start
                    window.append(losses)
                    if np.isfinite(losses["loss"]):
                        loss_ema = (
                            losses["loss"]
                            if loss_ema is None
                            else 0.95 * loss_ema + 0.05 * losses["loss"]
                        )
                    bar.update(1)
                    bar.set_postfix(
                        loss="nan" if loss_ema is None else f"{loss_ema:.3f}",
                        lr=f"{self.scheduler.get_last_lr()[0]:.2e}",
                        refresh=False,
                    )
                    if self.iteration % tc.log_every == 0:
                        records.append(self._log_window(log, window))
                        window = []
                    if self.iteration % tc.val_every == 0:
                        records.append(self._validate(log, bar))
                        plot_training_curves(records, self.curves_path)
                    if time.monotonic() - last_save >= 60.0 * tc.checkpoint_minutes:
                        self.save()
                        last_save = time.monotonic()
                    if stop.requested:
                        stopped_by = stop.signal_name or "signal"
                        break
                    if deadline is not None and time.monotonic() >= deadline:
                        stopped_by = "max_minutes"
                        break
                validated = (self.progress.last_validation or {}).get("iteration") == self.iteration
                if (
                    stopped_by in ("max_iterations", "max_minutes")
                    and not validated
                    and self.iteration > 0
                ):
                    records.append(self._validate(log, bar))
            finally:
                bar.close()
                torch.set_num_threads(previous_threads)
                # Also reached on a second Ctrl-C (KeyboardInterrupt): the state is that of the
                # last completed step unless the interrupt hit optimizer.step itself.
                self.progress.wall_time_s = self.wall_time_s()
                self._session_start = None
                self.save()
                log.write(
                    "event",
                    self.iteration,
                    message="finish",
                    path=str(self.last_path),
                    stopped_by=stopped_by,
                    wall_time_s=self.progress.wall_time_s,
                )
                log.close()
                plot_training_curves(read_run_log(self.log_path), self.curves_path)
        return TrainingResult(self.iteration, self.progress, stopped_by, self.run_dir)

    def _log_window(self, log: RunLog, window: list[dict[str, float]]) -> dict:
        """One "train" record: means of the loss terms and timings over the window's steps."""
        # Skipped (non-finite) steps are left out of the means; skipped_steps counts them.
        means = {name: _finite_mean([w[name] for w in window]) for name in window[0]}
        sec_per_it = means["data_wait_s"] + means["step_s"]
        return log.write(
            "train",
            self.iteration,
            lr=self.scheduler.get_last_lr()[0],
            sec_per_it=sec_per_it,
            skipped_steps=self.progress.skipped_steps,
            **means,
        )

    def _validate(self, log: RunLog, bar: tqdm) -> dict:
        metrics = validate(self.model, self.val_pairs, show_progress=self.show_progress)
        record = log.write("validation", self.iteration, **metrics)
        metrics["iteration"] = self.iteration
        self.progress.last_validation = metrics
        bar.write(
            f"[it {self.iteration}] val RR {100 * metrics['RR']:.1f} %  "
            f"RRE {metrics['RRE']:.2f} deg  RTE {metrics['RTE']:.2f} m  "
            f"PIR {metrics['PIR']:.3f}  IR {metrics['IR']:.3f}"
        )
        if self.progress.is_better(metrics):
            self.progress.best_validation = metrics
            self.save(self.best_path)
        # The mixed validation set saturates (a pair is ~2 %), so a ship decision needs the
        # validated candidates themselves, evaluated on other data (real drives, thinned scans).
        # Saved after the best is updated, so that a candidate's summary counts its own result.
        self.save(self.validated_dir / f"it_{self.iteration}.pt")
        return record
