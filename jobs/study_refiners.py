"""``labelformer study-refiners [settings=[...]] [methods=[none,auto4d,3dal,labelformer]]``"""

from __future__ import annotations

import sys

from jobs._entry import run_job
from workflows.study_refiners import StudyRefinersConfig, run_study_refiners


def _run(cfg: StudyRefinersConfig) -> int:
    sys.stdout.write(run_study_refiners(cfg).read_text())
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_job("study-refiners", StudyRefinersConfig, argv, _run)


if __name__ == "__main__":
    sys.exit(main())
