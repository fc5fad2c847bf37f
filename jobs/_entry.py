"""Shared argument handling for jobs: ``[--config FILE] [--show-config] [--debug] [key.sub=value ...]``.

``run_job`` is every job's ``main``: a bad input the job refuses (a path, a key, a checkpoint, an
output in use, an unreachable cluster) ends it with one line on stderr and exit status 2; the
traceback is shown only with ``--debug``."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeVar

import yaml

from labelformer_core.assets import shipped_configs_dir
from labelformer_core.config import ConfigError, load_config, to_dict
from labelformer_core.io.lease import OutputInUseError

T = TypeVar("T")
CONFIG_DIR = shipped_configs_dir()


def parse_job_args(job: str, cls: type[T], argv: Sequence[str] | None) -> T:
    """Parse a job's command line into its frozen config. Default file: ``configs/<job>.yaml``."""
    usage = (importlib.import_module(f"jobs.{job.replace('-', '_')}").__doc__ or "").strip()
    parser = argparse.ArgumentParser(
        prog=f"labelformer {job}",
        description=(cls.__doc__ or "").strip(),
        epilog=f"example: {usage.strip('`')}" if usage else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--config", default=None, help=f"YAML config (default: configs/{job}.yaml)")
    parser.add_argument("--log-level", default="INFO")
    parser.add_argument(
        "--show-config", action="store_true", help="print every key with its value (YAML) and exit"
    )
    parser.add_argument("--debug", action="store_true", help="on an error, show its full traceback")
    parser.add_argument(
        "overrides", nargs="*", help="dotted overrides key.sub=value (every key: --show-config)"
    )
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    logging.basicConfig(
        level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    path = Path(args.config) if args.config else CONFIG_DIR / f"{job.replace('-', '_')}.yaml"
    if args.config is None and not path.is_file():
        path = None
    try:
        cfg = load_config(cls, path, args.overrides)
    except ConfigError as err:
        parser.error(str(err))
    if args.show_config:
        sys.stdout.write(yaml.safe_dump(to_dict(cfg), sort_keys=False))
        sys.exit(0)
    logging.getLogger(f"jobs.{job}").info("config: %s", to_dict(cfg))
    return cfg


# what a job refuses with one line: ValueError covers ConfigError, AV2FormatError, CheckpointError,
# OutputError; OSError covers missing files, permissions and ConnectionError; ImportError a missing
# fsspec backend (s3fs, gcsfs)
USER_ERRORS = (ValueError, OSError, ImportError, OutputInUseError)


def run_job(job: str, cls: type[T], argv: Sequence[str] | None, body: Callable[[T], int | None]) -> int:
    """Parse the command line into ``cls``, run ``body(cfg)``; its result is the exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    cfg = parse_job_args(job, cls, args)
    try:
        return int(body(cfg) or 0)
    except USER_ERRORS as err:
        if "--debug" in args:
            raise
        message = " ".join(str(err).split()) or type(err).__name__
        sys.stderr.write(f"labelformer {job}: error: {message} (--debug shows the traceback)\n")
        return 2
