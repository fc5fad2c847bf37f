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
class RayCluster:
    """Where a job's Ray runs."""

    # keys that belong to the job's actor pools, not here (named in the error for the old spelling)
    moved_keys: ClassVar[dict[str, str]] = {
        "num_actors": "the job's pool: detect.num_actors / refine.num_actors",
        "cpus_per_actor": "the job's pool: detect.cpus_per_actor / refine.cpus_per_actor",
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
class RayConfig(RayCluster):
    """Where a job's Ray runs, and its one actor pool (``map_rows_with_actors``)."""

    moved_keys: ClassVar[dict[str, str]] = {}
    num_actors: int = 2
    cpus_per_actor: float = 0.5  # fractional, so two actors and the driver's tasks never deadlock on 2 cores

    def __post_init__(self) -> None:
        super().__post_init__()
        require_at_least(self, {"num_actors": 1})
        if not self.cpus_per_actor > 0:
            raise ValueError(f"cpus_per_actor must be > 0, got {self.cpus_per_actor}")

    def cluster(self) -> RayCluster:
        return RayCluster(self.address, self.num_cpus, self.object_store_mb, self.connect_timeout_s)


def absolute_url(url: str) -> str:
    """A local path made absolute (Ray workers run in another working directory); URLs unchanged."""
    return url if "://" in url else os.path.abspath(url)


def check_ray_address(cfg: RayCluster) -> None:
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


def init_ray(cfg: RayCluster) -> None:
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
