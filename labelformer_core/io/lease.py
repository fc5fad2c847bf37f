"""One writer per output folder: a lease file held for the whole run.

    with OutputLease.acquire("out/labels", job="autolabel"):
        ...  # a second acquire of out/labels, from any process, raises OutputInUseError

The lease is ``<folder>/_LEASE``, a small JSON file naming its holder (host, pid, start time, job).
On a local or NFS folder the holder keeps it ``flock``-ed: the kernel frees the lock when the holder
dies, however it dies, so a lease whose lock is free is stale and is taken over with a warning that
names the dead owner. On other file systems (object stores have no locks) the holder renews the file
every ``renew_s`` seconds and a lease not renewed for ``expire_s`` seconds counts as stale; there,
two writers starting within the same moment can both win (nothing creates a file atomically).
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import logging
import os
import socket
import threading
import time
import uuid
from dataclasses import dataclass

from fsspec.implementations.local import LocalFileSystem

from labelformer_core.io.fs import join, resolve
from labelformer_core.io.schemas import LEASE_FILE

logger = logging.getLogger(__name__)


class OutputInUseError(RuntimeError):
    """Another live run holds the output's lease."""


@dataclass(frozen=True)
class LeaseHolder:
    host: str
    pid: int
    job: str
    started_at: str  # ISO 8601, local time of the holder
    token: str  # unique per acquisition
    renewed_at: float  # seconds since the epoch

    def describe(self) -> str:
        return f"{self.job} (pid {self.pid} on {self.host}, started {self.started_at})"

    @classmethod
    def parse(cls, data: bytes) -> LeaseHolder | None:
        try:
            return cls(**json.loads(data.decode()))
        except (ValueError, TypeError, UnicodeDecodeError):
            return None  # empty (a holder between create and write) or garbled

    def encode(self) -> bytes:
        return json.dumps(dataclasses.asdict(self), sort_keys=True).encode()


class OutputLease:
    """The held lease of one output folder; ``release()`` (or leaving the ``with``) gives it up."""

    def __init__(self, url: str, path: str, holder: LeaseHolder, fs, fd: int | None) -> None:
        self.url, self.path, self.holder, self._fs, self._fd = url, path, holder, fs, fd
        self._stop = threading.Event()
        self._renewer: threading.Thread | None = None

    @classmethod
    def acquire(cls, url: str, job: str, expire_s: float = 300.0, renew_s: float = 30.0) -> OutputLease:
        fs, root = resolve(url)
        fs.makedirs(root, exist_ok=True)
        holder = LeaseHolder(
            host=socket.gethostname(),
            pid=os.getpid(),
            job=job,
            started_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            token=uuid.uuid4().hex,
            renewed_at=time.time(),
        )
        path = join(root, LEASE_FILE)
        if isinstance(fs, LocalFileSystem):
            return cls(url, path, holder, fs, _lock_local(url, path, holder))
        lease = cls(url, path, holder, fs, None)
        lease._take_remote(expire_s)
        lease._renewer = threading.Thread(target=lease._renew, args=(renew_s,), daemon=True)
        lease._renewer.start()
        return lease

    def held(self) -> bool:
        """Whether this lease is still ours (its file is there and names us)."""
        if self._fd is not None:
            try:
                return os.fstat(self._fd).st_ino == os.stat(self.path).st_ino
            except OSError:
                return False
        current = _read_remote(self._fs, self.path)
        return current is not None and current.token == self.holder.token

    def release(self) -> None:
        self._stop.set()
        if self._renewer is not None:
            self._renewer.join()
        if self._fd is not None:
            if self.held():
                os.unlink(self.path)  # unlinked while locked: a waiter on the old file sees it is gone
            os.close(self._fd)
            self._fd = None
        elif self.held():
            self._fs.rm(self.path)

    def __enter__(self) -> OutputLease:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def _take_remote(self, expire_s: float) -> None:
        previous = _read_remote(self._fs, self.path)
        if previous is not None:
            age = time.time() - previous.renewed_at
            if age < expire_s:
                raise OutputInUseError(_in_use(self.url, previous, self.path))
            logger.warning(
                "%s: took over the lease of %s (not renewed for %.0f s)", self.url, previous.describe(), age
            )
        self._fs.pipe(self.path, self.holder.encode())
        current = _read_remote(self._fs, self.path)
        if current is None or current.token != self.holder.token:
            raise OutputInUseError(_in_use(self.url, current, self.path))

    def _renew(self, renew_s: float) -> None:
        while not self._stop.wait(renew_s):
            if not self.held():
                logger.error("%s: the lease was taken by another run", self.url)
                return
            self.holder = dataclasses.replace(self.holder, renewed_at=time.time())
            self._fs.pipe(self.path, self.holder.encode())


def _in_use(url: str, holder: LeaseHolder | None, path: str) -> str:
    who = holder.describe() if holder is not None else "another run"
    return (
        f"output {url} is in use by {who}: one run per output at a time (lease {path}); "
        "wait for it to finish or choose another output"
    )


def _lock_local(url: str, path: str, holder: LeaseHolder) -> int:
    """The locked descriptor of the lease file, holding ``holder``; raises OutputInUseError."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            previous = LeaseHolder.parse(_read_fd(fd))
            os.close(fd)
            raise OutputInUseError(_in_use(url, previous, path)) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # its holder released it (unlinked the file) between our open and lock: again
    previous = LeaseHolder.parse(_read_fd(fd))
    if previous is not None:
        logger.warning(
            "%s: took over the lease of %s, which ended without releasing it", url, previous.describe()
        )
    data = holder.encode()
    os.ftruncate(fd, 0)
    os.pwrite(fd, data, 0)
    os.fsync(fd)
    return fd


def _read_fd(fd: int) -> bytes:
    return os.pread(fd, 1 << 16, 0)


def _read_remote(fs, path: str) -> LeaseHolder | None:
    try:
        return LeaseHolder.parse(fs.cat_file(path))
    except FileNotFoundError:
        return None
