"""The content fingerprint of a log: every byte counts (a same-size change is seen), an unchanged
file is not read again, a file modified around the time it was hashed always is."""

import os
import time

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather

from labelformer_core.io import AV2Log
from labelformer_core.provenance import Fingerprint, input_fingerprint
from labelformer_core.sim import simulate_snippet


def _shift_x_same_size(path) -> None:
    table = feather.read_table(path)
    x = (table["x"].to_numpy().astype(np.float32) + 30.0).astype(np.float16)
    table = table.set_column(table.schema.get_field_index("x"), "x", pa.array(x, pa.float16()))
    size = path.stat().st_size
    feather.write_feather(table, path, compression="uncompressed")
    assert path.stat().st_size == size


def _age(root, seconds: float) -> None:
    old = time.time() - seconds
    for dirpath, _, names in os.walk(root):
        for name in names:
            os.utime(os.path.join(dirpath, name), (old, old))


def test_same_size_content_change_changes_the_fingerprint_and_an_unchanged_log_keeps_it(tmp_path):
    simulate_snippet(str(tmp_path), "s0", 3, duration_s=0.3)
    _age(tmp_path / "s0", 60)
    first = input_fingerprint(AV2Log.open(str(tmp_path), "s0"))
    assert len(first.digest) == 16 and any(rel.startswith("sensors/lidar/") for rel in first.files)
    assert input_fingerprint(AV2Log.open(str(tmp_path), "s0"), first).digest == first.digest
    sweep = sorted((tmp_path / "s0" / "sensors" / "lidar").iterdir())[1]
    _shift_x_same_size(sweep)
    changed = input_fingerprint(AV2Log.open(str(tmp_path), "s0"), first)
    assert changed.digest != first.digest
    rel = f"sensors/lidar/{sweep.name}"
    assert changed.files[rel][2] != first.files[rel][2]  # re-read: its modification time changed


def test_an_unchanged_file_is_not_read_again_but_a_recently_modified_one_is(tmp_path):
    simulate_snippet(str(tmp_path), "s0", 3, duration_s=0.3)
    _age(tmp_path / "s0", 60)
    log = AV2Log.open(str(tmp_path), "s0")
    real = input_fingerprint(log)
    # a cache that lies about one old file's digest: a cached entry is trusted, so the lie shows
    rel = "city_SE3_egovehicle.feather"
    lying = Fingerprint(real.digest, {**real.files, rel: [*real.files[rel][:2], "0" * 64]}, real.hashed_at)
    assert input_fingerprint(log, lying).files[rel][2] == "0" * 64
    # the same lie about a file modified just before it was hashed is not trusted: it is re-read
    os.utime(tmp_path / "s0" / rel, None)
    recent = input_fingerprint(log)
    lying = Fingerprint(
        recent.digest, {**recent.files, rel: [*recent.files[rel][:2], "0" * 64]}, recent.hashed_at
    )
    assert input_fingerprint(log, lying).files[rel][2] == real.files[rel][2]
