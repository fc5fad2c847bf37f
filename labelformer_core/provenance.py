"""What identifies an output's inputs: file digests, config hashes, the code version, and a log's
content fingerprint.

``input_fingerprint`` digests every byte of a log's files, so any change of content is seen, however
small and whatever it does to the file sizes. A rerun need not read unchanged files again: the
fingerprint comes with its ``FileDigests`` table (per file: size, modification time, XXH3-128),
stored in the commit record, and a file whose size and modification time are the table's is not
re-read. A file modified within ``RACY_S`` of the moment it was hashed is always re-read (its
timestamp cannot tell a later rewrite from the hashed version: git's "racy" case).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import posixpath
import time
from dataclasses import dataclass
from pathlib import Path

import xxhash

from labelformer_core.io.av2 import AV2Log
from labelformer_core.io.fs import resolve

RACY_S = 2.0
CHUNK_BYTES = 1 << 20

# relative path -> [size, modification time (fsspec's marker, as text), XXH3-128 hex]
FileDigests = dict[str, list]


def file_digest(path: str | Path) -> str:
    """SHA-256 (first 16 hex digits) of a file's bytes: what identifies a checkpoint in a config hash."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(CHUNK_BYTES), b""):
            digest.update(chunk)
    return digest.hexdigest()[:16]


def config_hash(config: dict) -> str:
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:16]


def code_version() -> str:
    """``<package version>+<digest of the library's source>``: the same on every worker of a run."""
    try:
        version = importlib.metadata.version("labelformer-on-ray")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return f"{version}+{digest.hexdigest()[:12]}"


def _modified(info: dict) -> str:
    """A file's modification marker as fsspec reports it (local: mtime; object stores: their own)."""
    for key in ("mtime", "LastModified", "last_modified", "updated", "created"):
        if info.get(key) is not None:
            return str(info[key])
    return ""


def _trusted(entry: list, size: int, modified: str, hashed_at: float) -> bool:
    if (
        not isinstance(entry, list)
        or len(entry) != 3
        or entry[0] != size
        or entry[1] != modified
        or not modified
    ):
        return False
    try:
        return float(modified) < hashed_at - RACY_S  # numeric (local) timestamps only
    except ValueError:
        return True


def listing_digest(root_url: str) -> str:
    """16 hex digits over every file under ``root_url``: its relative path, size and modification
    marker (metadata only, nothing read: cheap on a large set; an edit that keeps both size and time
    goes unseen)."""
    fs, root = resolve(root_url)
    entries = sorted(
        (posixpath.relpath(path, root), int(info.get("size") or 0), _modified(info))
        for path, info in fs.find(root, detail=True).items()
    )
    return hashlib.sha256(json.dumps(entries).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Fingerprint:
    digest: str  # 16 hex digits over every file's relative path and content
    files: FileDigests
    hashed_at: float  # seconds since the epoch, taken before the first file was looked at


def input_fingerprint(log: AV2Log, cached: Fingerprint | None = None) -> Fingerprint:
    """The content fingerprint of ``log``; files unchanged since ``cached`` (an earlier fingerprint of
    the same log) are not read again."""
    hashed_at = time.time()
    table: FileDigests = {}
    for path, info in sorted(log.fs.find(log.path, detail=True).items()):
        rel = posixpath.relpath(path, log.path)
        size, modified = int(info.get("size") or 0), _modified(info)  # stat before reading
        entry = cached.files.get(rel) if cached is not None else None
        if entry is not None and _trusted(entry, size, modified, cached.hashed_at):
            table[rel] = entry
            continue
        digest = xxhash.xxh3_128()  # change detection, not security: ~15x BLAKE2b's speed on this CPU
        with log.fs.open(path, "rb") as f:
            for chunk in iter(lambda: f.read(CHUNK_BYTES), b""):
                digest.update(chunk)
        table[rel] = [size, modified, digest.hexdigest()]
    listing = json.dumps(sorted((rel, entry[2]) for rel, entry in table.items()))
    return Fingerprint(hashlib.sha256(listing.encode()).hexdigest()[:16], table, hashed_at)


def fingerprint_from_record(record: dict) -> Fingerprint | None:
    """The fingerprint a commit record stored (``to_record``); None for a record without one."""
    files, hashed_at = record.get("input_files"), record.get("input_hashed_at")
    if not isinstance(files, dict) or not isinstance(hashed_at, int | float):
        return None
    return Fingerprint(str(record.get("input_fingerprint", "")), files, float(hashed_at))


def to_record(fingerprint: Fingerprint) -> dict:
    return {
        "input_fingerprint": fingerprint.digest,
        "input_files": fingerprint.files,
        "input_hashed_at": fingerprint.hashed_at,
    }
