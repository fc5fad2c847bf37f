"""Fault injection for the fault-tolerance tests, and nothing else: the driver reads the environment
variable ``LABELFORMER_FAULTS`` (a JSON object of ``FaultPlan`` fields) and hands the plan to the
actors with their config. Unset (every real run), no fault exists and no hook does anything.

    LABELFORMER_FAULTS='{"dir": "/tmp/faults", "refine_sigkill_on": "s1"}'

Each fault fires once per ``dir`` (an exclusively created marker file), so the restarted actor or the
retried task that follows it runs normally, as after a real crash.
"""

from __future__ import annotations

import json
import logging
import os
import signal
from dataclasses import dataclass

from labelformer_core.config import from_dict

logger = logging.getLogger(__name__)

ENV = "LABELFORMER_FAULTS"


@dataclass(frozen=True)
class FaultPlan:
    dir: str  # where the once-only markers go
    detect_init_fail_once: bool = False  # the first detect actor raises in __init__
    refine_sigkill_on: str = ""  # log id: its refine actor SIGKILLs itself, labels written but not committed
    driver_sigkill_after: str = ""  # log id: once it is committed, the driver is SIGKILLed
    driver_pid: int = 0  # filled in by the driver

    @classmethod
    def from_env(cls) -> FaultPlan | None:
        text = os.environ.get(ENV, "")
        if not text:
            return None
        plan = from_dict(cls, json.loads(text), ENV)
        os.makedirs(plan.dir, exist_ok=True)
        logger.warning("fault injection on (%s): %s", ENV, plan)
        return plan

    def fire_once(self, name: str) -> bool:
        try:
            os.close(os.open(os.path.join(self.dir, name), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return False
        return True


def on_detect_init(plan: FaultPlan | None) -> None:
    if plan is not None and plan.detect_init_fail_once and plan.fire_once("detect_init"):
        raise RuntimeError("injected fault: detect actor __init__ failed")


def on_written(plan: FaultPlan | None, log_id: str) -> None:
    """Between writing a snippet's labels and moving them into place."""
    if plan is not None and plan.refine_sigkill_on == log_id and plan.fire_once(f"refine_kill_{log_id}"):
        os.kill(os.getpid(), signal.SIGKILL)


def on_committed(plan: FaultPlan | None, log_id: str) -> None:
    if (
        plan is not None
        and plan.driver_sigkill_after == log_id
        and plan.driver_pid
        and plan.fire_once(f"driver_kill_{log_id}")
    ):
        os.kill(plan.driver_pid, signal.SIGKILL)
