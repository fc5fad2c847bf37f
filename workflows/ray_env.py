"""Starting or joining Ray: a capped local Ray on this machine by default, a cluster by address."""

from __future__ import annotations

import logging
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
