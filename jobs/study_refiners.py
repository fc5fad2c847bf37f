"""``labelformer study-refiners [settings=[...]] [methods=[none,auto4d,3dal,labelformer]]``"""

from __future__ import annotations

import sys

from jobs._entry import parse_job_args
from workflows.study_refiners import StudyRefinersConfig, run_study_refiners


def main(argv: list[str] | None = None) -> int:
    cfg = parse_job_args("study-refiners", StudyRefinersConfig, argv)
    sys.stdout.write(run_study_refiners(cfg).read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
