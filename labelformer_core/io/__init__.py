"""AV2 sensor-log I/O through fsspec (local paths, ``file://``, ``memory://``, any fsspec URL).

Every reader validates what it reads and raises :class:`AV2FormatError` naming the file and the
problem. The one lenient case: non-finite (NaN/inf) LiDAR points are dropped, counted in
``Sweep.num_dropped_nonfinite`` and logged as a warning, since a few bad returns should not fail a
15 s snippet; every other problem raises.
"""

from labelformer_core.io.av2 import (
    AV2Log,
    Calibration,
    Cuboids,
    EgoPoses,
    LogWriter,
    Sweep,
    list_logs,
)
from labelformer_core.io.errors import AV2FormatError

__all__ = [
    "AV2FormatError",
    "AV2Log",
    "Calibration",
    "Cuboids",
    "EgoPoses",
    "LogWriter",
    "Sweep",
    "list_logs",
]
