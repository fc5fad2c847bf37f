"""fsspec helpers: resolve a URL once, read and write Feather files atomically."""

from __future__ import annotations

import os
import posixpath
import re
import uuid
from collections.abc import Iterator
from contextlib import contextmanager

import fsspec
import pyarrow as pa
import pyarrow.feather as feather
from fsspec import AbstractFileSystem

from labelformer_core.io.errors import AV2FormatError


def resolve(url: str) -> tuple[AbstractFileSystem, str]:
    """A URL or local path -> (filesystem, path inside it)."""
    try:
        fs, path = fsspec.core.url_to_fs(str(url))
    except ImportError as err:  # "Install s3fs to access S3": say which URL needs it
        raise ImportError(f"{url}: {err}") from err
    return fs, path.rstrip("/") if path not in ("/", "") else path


def join(*parts: str) -> str:
    return posixpath.join(*parts)


def read_feather(fs: AbstractFileSystem, path: str, display: str | None = None) -> pa.Table:
    """Read a whole Feather (Arrow IPC) file; zero-byte, truncated or garbled files raise AV2FormatError."""
    name = display or fs.unstrip_protocol(path)
    if not fs.exists(path):
        raise AV2FormatError(name, "file not found")
    size = fs.size(path)
    if size == 0:
        raise AV2FormatError(name, "empty file (0 bytes)")
    try:
        with fs.open(path, "rb") as f:
            return feather.read_table(f)
    except (pa.ArrowInvalid, pa.ArrowIOError, OSError, ValueError) as err:
        raise AV2FormatError(name, f"not a readable Feather file ({size} bytes; truncated?): {err}") from err


def write_feather_atomic(fs: AbstractFileSystem, path: str, table: pa.Table) -> None:
    """Write to a temporary sibling, then rename, so readers never see a half-written file."""
    parent = posixpath.dirname(path)
    if parent:
        fs.makedirs(parent, exist_ok=True)
    tmp = temp_sibling(path)
    try:
        with fs.open(tmp, "wb") as f:
            feather.write_feather(table, f, compression="uncompressed")
        fs.mv(tmp, path)
    finally:
        if fs.exists(tmp):
            fs.rm(tmp)


def write_text_atomic(path: str, text: str) -> None:
    """A local text file (a report, a result record) written whole or not at all."""
    tmp = temp_sibling(path)
    try:
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def commit_dir(fs: AbstractFileSystem, tmp_path: str, final_path: str) -> None:
    """Move a fully written folder into place (replacing an older one), so readers see all or nothing."""
    if fs.exists(final_path):
        fs.rm(final_path, recursive=True)
    fs.mv(tmp_path, final_path, recursive=True)


@contextmanager
def committed_dir(url: str, name: str) -> Iterator[str]:
    """Write the folder ``<url>/<name>`` all or nothing: yields the base name of a hidden sibling to
    write into (under ``url``), moves it into place (replacing an older one) when the block ends
    without an error, and removes it whatever happens."""
    fs, root = resolve(url)
    final = join(root, name)
    tmp = temp_sibling(final)
    try:
        yield posixpath.basename(tmp)
        commit_dir(fs, tmp, final)
    finally:
        if fs.exists(tmp):
            fs.rm(tmp, recursive=True)


def temp_sibling(path: str) -> str:
    """A hidden, unique sibling name for writing ``path`` before committing it."""
    return join(posixpath.dirname(path), f".{posixpath.basename(path)}.tmp-{uuid.uuid4().hex}")


_TEMP_NAME = re.compile(r"^\..+\.tmp-[0-9a-f]{32}$")


def is_temp_name(name: str) -> bool:
    """Whether ``name`` (a base name) is a ``temp_sibling``: a write in progress, or a dead writer's."""
    return bool(_TEMP_NAME.match(name))


def remove_stale_temps(fs: AbstractFileSystem, root: str) -> list[str]:
    """Remove the ``temp_sibling`` leftovers of writers that died before committing (call it only
    when no writer is active on ``root``); returns their names."""
    if not fs.isdir(root):
        return []
    stale = [e for e in fs.ls(root, detail=False) if is_temp_name(posixpath.basename(e.rstrip("/")))]
    for path in stale:
        fs.rm(path, recursive=True)
    return [posixpath.basename(p.rstrip("/")) for p in stale]
