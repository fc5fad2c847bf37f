"""``labelformer autolabel input=<url> output=<url> [domain=urban|highway] [refiner.method=...]
[detector.checkpoint=...] [refiner.checkpoint=...] [ray.address=...]``"""

from __future__ import annotations

import sys

from jobs._entry import parse_job_args
from workflows.autolabel import AutolabelConfig, run_autolabel


def main(argv: list[str] | None = None) -> int:
    cfg = parse_job_args("autolabel", AutolabelConfig, argv)
    manifest = run_autolabel(cfg)
    return 0 if all(r["status"] == "ok" for r in manifest) else 1


if __name__ == "__main__":
    sys.exit(main())
