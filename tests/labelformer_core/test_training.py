"""The shared training bookkeeping: schedule, budgets, report cadence, resume."""

import pytest
import torch

from labelformer_core.training import OptimSettings, TrainingRun, warmup_cosine_lr


def test_schedule_by_hand():
    assert warmup_cosine_lr(0, 100, 1.0, 10) == pytest.approx(0.1)
    assert warmup_cosine_lr(9, 100, 1.0, 10) == pytest.approx(1.0)
    assert warmup_cosine_lr(10, 100, 1.0, 10) == pytest.approx(1.0)
    assert warmup_cosine_lr(55, 100, 1.0, 10) == pytest.approx(0.55)  # half-way: 0.1 + 0.9 / 2
    assert warmup_cosine_lr(100, 100, 1.0, 10) == pytest.approx(0.1)


def test_reports_checkpoints_and_resume():
    reports = []
    model = torch.nn.Linear(2, 1)
    settings = OptimSettings(
        lr=0.1,
        weight_decay=0.0,
        warmup_steps=1,
        grad_clip=1.0,
        checkpoint_every_steps=4,
        report_every_steps=2,
    )
    run = TrainingRun(
        model,
        settings=settings,
        total_steps=5,
        report=lambda m, s: reports.append((m["step"], s is not None)),
        model_config={"kind": "test"},
    )
    x = torch.ones(3, 2)
    while not run.done:
        run.optimize(model(x).pow(2).mean(), {"extra": 1.0})
    assert [r[0] for r in reports] == [2, 4, 5] and [r[1] for r in reports] == [False, True, True]
    state = run.finish()
    assert (
        state["step"] == 5 and state["config"] == {"kind": "test"} and len(reports) == 3
    )  # a budget ended it
    quiet = dict(settings=settings, total_steps=7, report=lambda m, s: None)
    again = TrainingRun(torch.nn.Linear(2, 1), **quiet, model_config={"kind": "test"}, state=state)
    assert again.step == 5 and torch.equal(again.core.weight, model.weight)
    with pytest.raises(ValueError, match="another model config"):
        TrainingRun(torch.nn.Linear(2, 1), **quiet, model_config={"kind": "other"}, state=state)


def test_a_non_finite_loss_or_gradient_stops_the_run_with_the_weights_untouched():
    model = torch.nn.Linear(2, 1)
    settings = OptimSettings(lr=0.1, weight_decay=0.0, warmup_steps=1, grad_clip=1.0)
    run = TrainingRun(
        model, settings=settings, total_steps=5, report=lambda m, s: None, model_config={"kind": "test"}
    )
    before = model.weight.detach().clone()
    with pytest.raises(FloatingPointError, match="non-finite loss nan at step 1"):
        run.optimize(model(torch.ones(1, 2)).sum() * float("nan"))
    x = torch.tensor([[float("inf"), 1.0]])  # finite loss (0 * inf is not taken), inf gradient
    with pytest.raises(FloatingPointError, match="non-finite gradient norm at step 1"):
        run.optimize(torch.where(torch.tensor(True), model(torch.ones(1, 2)), model(x)).sum())
    assert torch.equal(model.weight, before) and run.step == 0
