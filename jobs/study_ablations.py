"""``labelformer study-ablations "train_data=[DIR]" val_tracks=DIR truth=DIR [rows=[M1,M9]] [train.max_steps=N]``"""

from __future__ import annotations

import sys

from jobs._entry import parse_job_args
from workflows.study_ablations import StudyAblationsConfig, run_study_ablations


def main(argv: list[str] | None = None) -> int:
    cfg = parse_job_args("study-ablations", StudyAblationsConfig, argv)
    sys.stdout.write(run_study_ablations(cfg).read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
