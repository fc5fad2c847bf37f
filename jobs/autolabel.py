"""``labelformer autolabel input=<url> output=<url> [domain=urban|highway] [refiner.method=...]
[detector.checkpoint=...] [refiner.checkpoint=...] [ray.address=...]``"""

from __future__ import annotations

import sys

from jobs._entry import run_job
from workflows.autolabel import AutolabelConfig, run_autolabel


def _run(cfg: AutolabelConfig) -> int:
    manifest = run_autolabel(cfg)
    return 0 if all(r.ok for r in manifest) else 1


def main(argv: list[str] | None = None) -> int:
    return run_job("autolabel", AutolabelConfig, argv, _run)


if __name__ == "__main__":
    sys.exit(main())
