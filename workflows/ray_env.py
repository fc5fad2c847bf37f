"""Starting or joining Ray: a capped local Ray on this machine by default, a cluster by address."""

from __future__ import annotations

import logging
import os
import socket
from dataclasses import dataclass
from typing import ClassVar

import ray

from labelformer_core.config import require_at_least

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RayConfig:
    """Where a job's Ray runs (its actor pools are the job's own keys: ``StageResources``)."""

    # keys that belong to the job's actor pools, not here (named in the error for the old spelling)
    moved_keys: ClassVar[dict[str, str]] = {
        "num_actors": "a pool's: detect.num_actors, refine.num_actors or simulate.num_actors",
        "cpus_per_actor": "a pool's: detect.cpus_per_actor, refine.cpus_per_actor or simulate.cpus_per_actor",
    }
    address: str | None = None  # None: start a local Ray; "auto" or "ray://host:10001": join a cluster
    num_cpus: int = 2  # local Ray only
    object_store_mb: int = 512  # local Ray only: capped so a 24 GiB machine keeps its memory
    connect_timeout_s: float = 10.0  # with an address: how long the cluster may take to answer

    def __post_init__(self) -> None:
        require_at_least(self, {"num_cpus": 1, "object_store_mb": 1})
        if not self.connect_timeout_s > 0:
            raise ValueError(f"connect_timeout_s must be > 0, got {self.connect_timeout_s}")


@dataclass(frozen=True)
class StageResources:
    """One actor pool: its size and each actor's share of a node."""

    num_actors: int = 1
    cpus_per_actor: float = 0.5  # fractional: two pools and Ray Data's own tasks fit on 2 cores
    gpus_per_actor: float = 0.0  # > 0 on a GPU cluster (the refiner)
    threads_per_actor: int = 1

    def __post_init__(self) -> None:
        require_at_least(self, {"num_actors": 1, "threads_per_actor": 1, "gpus_per_actor": 0})
        if not self.cpus_per_actor > 0:
            raise ValueError(f"cpus_per_actor must be > 0, got {self.cpus_per_actor}")


def absolute_url(url: str) -> str:
    """A local path made absolute (Ray workers run in another working directory); URLs unchanged."""
    return url if "://" in url else os.path.abspath(url)


def check_ray_address(cfg: RayConfig) -> None:
    """Refuse an address where no cluster answers, before any work (``ray.init`` would retry for
    minutes). ``auto`` is left to ``ray.init``, which fails at once when no cluster runs here."""
    if cfg.address is None or cfg.address in ("auto", "local"):
        return
    host, sep, port = cfg.address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"ray.address={cfg.address!r}: expected auto, <host>:<port> or ray://<host>:<port>")
    try:
        socket.create_connection((host, int(port)), timeout=cfg.connect_timeout_s).close()
    except OSError as err:
        raise ConnectionError(
            f"ray.address={cfg.address}: no Ray cluster answers there within {cfg.connect_timeout_s:g} s "
            f"({err}); check the address, or leave ray.address unset for a local Ray"
        ) from err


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


def actor_pool(
    ds: ray.data.Dataset, udf: type, udf_kwargs: dict, stage: StageResources, n: int
) -> ray.data.Dataset:
    """``ds`` through a pool of ``udf`` actors (constructed once per actor with ``udf_kwargs``), one row
    per call; at most ``n`` actors (the number of rows)."""
    return ds.map_batches(
        udf,
        fn_constructor_kwargs=udf_kwargs,
        batch_size=1,
        compute=ray.data.ActorPoolStrategy(size=max(1, min(stage.num_actors, n))),
        num_cpus=stage.cpus_per_actor,
        num_gpus=stage.gpus_per_actor,
    )


def map_rows_with_actors(
    rows: list[dict], udf: type, udf_kwargs: dict, cfg: RayConfig, stage: StageResources, key: str = "log_id"
) -> list[dict]:
    """One Ray Data row per item through ``actor_pool``; returns the output rows sorted by ``key``."""
    init_ray(cfg)
    ds = ray.data.from_items(rows, override_num_blocks=len(rows))
    return sorted(actor_pool(ds, udf, udf_kwargs, stage, len(rows)).take_all(), key=lambda r: r[key])
