"""What the content fingerprint costs autolabel: per log, the first fingerprint (every byte read and
hashed, as a detect actor does) and a rerun's (files unchanged since: only listed and stat-ed).

    python benchmarks/fingerprint.py [--data data/urban-val] [--logs 3]

Prints seconds and MB per log and the ratio cached / first.
"""

from __future__ import annotations

import argparse
import time

from labelformer_core.io import AV2Log, list_logs
from labelformer_core.provenance import input_fingerprint


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="data/urban-val")
    ap.add_argument("--logs", type=int, default=3)
    args = ap.parse_args()
    for log_id in list_logs(args.data)[: args.logs]:
        log = AV2Log.open(args.data, log_id)
        t0 = time.perf_counter()
        first = input_fingerprint(log)
        t1 = time.perf_counter()
        cached = input_fingerprint(log, first)
        t2 = time.perf_counter()
        assert cached.digest == first.digest
        mb = sum(entry[0] for entry in first.files.values()) / 1e6
        print(
            f"{log_id}: {len(first.files)} files, {mb:.0f} MB: first {t1 - t0:.3f} s "
            f"({mb / (t1 - t0):.0f} MB/s), rerun {1e3 * (t2 - t1):.1f} ms, ratio {(t2 - t1) / (t1 - t0):.3f}"
        )


if __name__ == "__main__":
    main()
