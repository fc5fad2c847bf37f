"""What every trainer here shares: AdamW with linear warm-up then cosine to lr / 10, gradient-norm
clipping, a step budget and a wall-time budget, progress every 20 steps, checkpoints as plain state.

The loops themselves (``detection/train.py``, ``refinement/train.py``) only build batches and losses:

    run = TrainingRun(model, settings=settings, total_steps=total_steps, report=report,
                      model_config=model_config, state=state)
    while run.epoch < epochs and not run.done:
        for batch in batches(run.epoch):
            if run.optimize(loss_of(batch), parts):
                break
        run.end_epoch()
    return run.finish()
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
import torch


def warmup_cosine_lr(step: int, total_steps: int, lr: float, warmup_steps: int) -> float:
    """Learning rate at optimizer step ``step`` (0-based) of ``total_steps``."""
    if step < warmup_steps:
        return lr * (step + 1) / warmup_steps
    frac = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
    return lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * frac)))


@dataclass(frozen=True)
class OptimSettings:
    lr: float
    weight_decay: float
    warmup_steps: int
    grad_clip: float
    time_budget_s: float = 0.0  # > 0: stop (and checkpoint) when the wall time is spent
    checkpoint_every_steps: int = 200
    report_every_steps: int = 20

    @classmethod
    def of(cls, train_cfg) -> OptimSettings:
        """From a trainer's config with the fields lr, weight_decay, warmup_steps, grad_clip,
        time_budget_s and checkpoint_every_steps."""
        return cls(
            train_cfg.lr,
            train_cfg.weight_decay,
            train_cfg.warmup_steps,
            train_cfg.grad_clip,
            train_cfg.time_budget_s,
            train_cfg.checkpoint_every_steps,
        )


class TrainingRun:
    """Optimizer, schedule, resume, budgets and reporting for one training run.

    ``report(metrics, state_or_None)`` gets the mean loss (and any extra metrics) every
    ``report_every_steps``, with a checkpoint every ``checkpoint_every_steps`` and at the end.
    ``model`` may be DDP-wrapped: the optimizer sees its parameters (or ``params``, a stage's subset),
    state goes through the module.
    """

    def __init__(
        self,
        model: torch.nn.Module,
        *,
        settings: OptimSettings,
        total_steps: int,
        report: Callable[[dict, dict | None], None],
        model_config: dict,
        state: dict | None = None,
        params: Iterable[torch.nn.Parameter] | None = None,
    ) -> None:
        self.model, self.core = model, getattr(model, "module", model)
        self.settings, self.total, self.report, self.model_config = (
            settings,
            max(1, total_steps),
            report,
            model_config,
        )
        self.params = list(model.parameters() if params is None else params)  # what this run trains
        self.opt = torch.optim.AdamW(self.params, lr=settings.lr, weight_decay=settings.weight_decay)
        self.step, self.epoch, self.done = 0, 0, False
        if state is not None:
            if state.get("config") != model_config:
                raise ValueError(
                    "the checkpoint to resume was trained with another model config "
                    f"({state.get('config')} vs {model_config}); start a new run (another name) instead"
                )
            self.core.load_state_dict(state["model"])
            self.opt.load_state_dict(state["optimizer"])
            self.step, self.epoch = int(state["step"]), int(state["epoch"])
        self._t0 = time.monotonic()
        self._window: dict[str, list[float]] = {}
        self.last: dict = {"step": self.step, "epoch": self.epoch, "loss": float("nan")}
        model.train()

    @property
    def lr(self) -> float:
        s = self.settings
        return warmup_cosine_lr(self.step, self.total, s.lr, s.warmup_steps)

    def checkpoint(self) -> dict:
        return {
            "model": self.core.state_dict(),
            "optimizer": self.opt.state_dict(),
            "step": self.step,
            "epoch": self.epoch,
            "config": self.model_config,
        }

    def optimize(self, loss: torch.Tensor, metrics: dict[str, float] | None = None) -> bool:
        """One optimizer step on ``loss``; returns True when a budget is spent (stop training).
        A non-finite loss or gradient stops the run (FloatingPointError) before it poisons the weights;
        the last checkpoint stays the one to resume from."""
        s = self.settings
        for g in self.opt.param_groups:
            g["lr"] = self.lr
        self.opt.zero_grad(set_to_none=True)
        if not bool(torch.isfinite(loss.detach())):
            raise FloatingPointError(f"non-finite loss {float(loss.detach())} at step {self.step + 1}")
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.params, s.grad_clip)
        if not bool(torch.isfinite(grad_norm)):  # the step would turn the weights into NaN
            raise FloatingPointError(
                f"non-finite gradient norm at step {self.step + 1} (loss {float(loss):.4f})"
            )
        self.opt.step()
        self.step += 1
        for k, v in {"loss": float(loss.detach()), **(metrics or {})}.items():
            self._window.setdefault(k, []).append(v)
        out_of_time = s.time_budget_s > 0 and time.monotonic() - self._t0 > s.time_budget_s
        self.done = self.step >= self.total or out_of_time
        if self.step % s.report_every_steps == 0 or self.done:
            self.last = {
                "step": self.step,
                "epoch": self.epoch,
                **{k: float(np.nanmean(v)) for k, v in self._window.items()},
                "lr": self.lr,
                "elapsed_s": time.monotonic() - self._t0,
            }
            self._window = {}
            with_state = self.step % s.checkpoint_every_steps == 0 or self.done
            self.report(self.last, self.checkpoint() if with_state else None)
        return self.done

    def end_epoch(self) -> None:
        if not self.done:
            self.epoch += 1

    def finish(self) -> dict:
        """The final state; reported as a checkpoint when the epochs ran out before a budget did."""
        if not self.done:
            self.report({**self.last, "epoch": self.epoch}, self.checkpoint())
        return self.checkpoint()
