"""The learning-rate schedule every trainer here uses: linear warm-up, then cosine to lr / 10."""

from __future__ import annotations

import math


def warmup_cosine_lr(step: int, total_steps: int, lr: float, warmup_steps: int) -> float:
    """Learning rate at optimizer step ``step`` (0-based) of ``total_steps``."""
    if step < warmup_steps:
        return lr * (step + 1) / warmup_steps
    frac = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
    return lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * frac)))
