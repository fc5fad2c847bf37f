"""``labelformer study-ablations "train_data=[DIR]" val_tracks=DIR truth=DIR [rows=[M1,M9]] [train.max_steps=N]``"""

from __future__ import annotations

import sys

from jobs._entry import run_job
from workflows.study_ablations import StudyAblationsConfig, run_study_ablations


def _run(cfg: StudyAblationsConfig) -> int:
    sys.stdout.write(run_study_ablations(cfg).read_text())
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_job("study-ablations", StudyAblationsConfig, argv, _run)


if __name__ == "__main__":
    sys.exit(main())
