"""What the studies share: a finished unit of work (an ablation row, a refiner on one setting) leaves
``result.json`` with its report and the exact settings it ran with, so a rerun with the same settings
reuses it and a study cut short resumes where it stopped."""

from __future__ import annotations

import json
from pathlib import Path

from labelformer_core.io.fs import write_text_atomic


def stored_report(path: Path, settings: dict) -> dict | None:
    """The stored report when ``path`` exists and ran with exactly ``settings``; else None."""
    if not path.exists():
        return None
    done = json.loads(path.read_text())
    return done["report"] if done.get("settings") == settings else None


def stored_seconds(path: Path) -> float | None:
    """How long the stored work took (None: not recorded)."""
    return json.loads(path.read_text()).get("seconds") if path.exists() else None


def store_report(path: Path, settings: dict, report: dict, seconds: float | None = None) -> None:
    """Written whole, once the work is complete (with the wall time it took, when given)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    done = {"settings": settings, "report": report, **({} if seconds is None else {"seconds": seconds})}
    write_text_atomic(str(path), json.dumps(done, indent=1))
