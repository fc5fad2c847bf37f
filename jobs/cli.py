"""``labelformer <job> [--config FILE] [key.sub=value ...]``: dispatches to ``jobs/<job>.py``."""

from __future__ import annotations

import importlib
import pkgutil
import sys

import jobs


def available_jobs() -> list[str]:
    return sorted(
        m.name.replace("_", "-")
        for m in pkgutil.iter_modules(jobs.__path__)
        if not m.name.startswith("_") and m.name != "cli"
    )


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    names = available_jobs()
    if not argv or argv[0] in ("-h", "--help"):
        sys.stdout.write(
            "usage: labelformer <job> [--config FILE] [key.sub=value ...]\njobs: " + ", ".join(names) + "\n"
        )
        return 0 if argv else 2
    job = argv[0]
    if job not in names:
        sys.stderr.write(f"labelformer: unknown job '{job}' (jobs: {', '.join(names)})\n")
        return 2
    module = importlib.import_module(f"jobs.{job.replace('-', '_')}")
    return int(module.main(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())
