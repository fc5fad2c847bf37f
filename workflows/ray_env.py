"""Starting or joining Ray: a capped local Ray on this machine by default, a cluster by address."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import ray

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RayConfig:
    address: str | None = None  # None: start a local Ray; "auto" or "ray://host:10001": join a cluster
    num_cpus: int = 2  # local Ray only
    object_store_mb: int = 512  # local Ray only: capped so a 24 GiB machine keeps its memory
    num_actors: int = 2
    cpus_per_actor: float = 0.5  # fractional, so two actors and the driver's tasks never deadlock on 2 cores


def absolute_url(url: str) -> str:
    """A local path made absolute (Ray workers run in another working directory); URLs unchanged."""
    return url if "://" in url else os.path.abspath(url)


def init_ray(cfg: RayConfig) -> None:
    if ray.is_initialized():
        return
    if cfg.address is None:
        ray.init(
            num_cpus=cfg.num_cpus,
            object_store_memory=cfg.object_store_mb * 1024 * 1024,
            include_dashboard=False,
            log_to_driver=True,
            configure_logging=False,
        )
        logger.info("started local Ray: %d CPUs, %d MB object store", cfg.num_cpus, cfg.object_store_mb)
    else:
        ray.init(address=cfg.address, configure_logging=False)
        logger.info("joined Ray cluster at %s", cfg.address)


def tolerate_actor_init_failures(retries: int = 2) -> None:
    """Ray Data's defaults fail the whole job when one actor's constructor fails once; retry it in
    the actor ``retries`` times, and replace up to ``retries`` actors in a row that die in ``__init__``
    (a transient failure: a file system hiccup, an out-of-memory kill). A constructor that always fails
    still fails the job, after the retries."""
    ctx = ray.data.DataContext.get_current()
    ctx.actor_init_retry_on_errors = True
    ctx.actor_init_max_retries = retries
    ctx.max_consecutive_actor_init_deaths = retries


def map_rows_with_actors(
    rows: list[dict], udf: type, udf_kwargs: dict, cfg: RayConfig, key: str = "log_id"
) -> list[dict]:
    """One Ray Data row per item through an actor pool of ``udf`` (constructed once per actor with
    ``udf_kwargs``), one item per call; returns the output rows sorted by ``key``."""
    init_ray(cfg)
    ds = ray.data.from_items(rows, override_num_blocks=len(rows))
    ds = ds.map_batches(
        udf,
        fn_constructor_kwargs=udf_kwargs,
        batch_size=1,
        compute=ray.data.ActorPoolStrategy(size=max(1, min(cfg.num_actors, len(rows)))),
        num_cpus=cfg.cpus_per_actor,
    )
    return sorted(ds.take_all(), key=lambda r: r[key])
