"""The AV2 map of a log (``<log>/map/``), the parts the project uses: drivable areas and ground height
(the simulator's replay) and the region of interest (the first stage's detection filter).

Layout (AV2 sensor dataset): ``log_map_archive_*.json`` (vector map, city frame; its
``drivable_areas`` each hold an ``area_boundary`` polygon of {x, y, z} vertices),
``*_ground_height_surface____*.npy`` (ground height, metres, NaN off the map, one cell per 0.3 m)
and ``*___img_Sim2_city.json`` (``R``, ``t``, ``s``: image xy = s * (R @ city xy + t); the raster is
indexed [row = image y, column = image x]).
"""

from __future__ import annotations

import json
import logging
import posixpath
from dataclasses import dataclass

import numpy as np
import shapely

from labelformer_core.io.av2 import AV2Log
from labelformer_core.io.errors import AV2FormatError
from labelformer_core.io.fs import join, resolve

logger = logging.getLogger(__name__)

MAP_DIR = "map"


@dataclass(frozen=True)
class LogMap:
    drivable: shapely.Geometry  # union of the drivable-area polygons, city frame
    ground_height_m: np.ndarray  # (H, W) float32, NaN off the map
    img_R: np.ndarray  # (2, 2) city -> image rotation
    img_t: np.ndarray  # (2,)
    img_scale: float  # image cells per metre

    def ground_height_at(self, city_xy: np.ndarray) -> np.ndarray:
        """(N,) ground height (city z, m) under each city-frame xy; NaN off the raster."""
        xy = np.asarray(city_xy, dtype=np.float64).reshape(-1, 2)
        img = self.img_scale * (xy @ self.img_R.T + self.img_t)  # (N, 2) image x, y
        col, row = np.round(img[:, 0]).astype(np.int64), np.round(img[:, 1]).astype(np.int64)
        h, w = self.ground_height_m.shape
        ok = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        out = np.full(len(xy), np.nan)
        out[ok] = self.ground_height_m[row[ok], col[ok]]
        return out

    def in_drivable(self, city_xy: np.ndarray) -> np.ndarray:
        """(N,) bool: the city-frame xy lies in a drivable area."""
        xy = np.asarray(city_xy, dtype=np.float64).reshape(-1, 2)
        return shapely.contains_xy(self.drivable, xy[:, 0], xy[:, 1])


@dataclass(frozen=True)
class RegionOfInterest:
    """AV2's region of interest: the drivable area dilated by ``dilation_m`` (the AV2 map API dilates
    by 5 m and its detection evaluation drops what lies outside); with ``keep_unmapped`` also the
    land off the map's extent (no ground height there: the map cannot say)."""

    area: shapely.Geometry  # the dilated drivable area, prepared
    log_map: LogMap
    dilation_m: float
    keep_unmapped: bool = False

    @classmethod
    def of(cls, log_map: LogMap, dilation_m: float, keep_unmapped: bool = False) -> RegionOfInterest:
        if not dilation_m > 0:
            raise ValueError(f"region of interest: dilation_m must be > 0, got {dilation_m}")
        area = shapely.buffer(log_map.drivable, dilation_m)
        shapely.prepare(area)
        return cls(area, log_map, float(dilation_m), keep_unmapped)

    def contains(self, city_xy: np.ndarray) -> np.ndarray:
        """(N,) bool: the city-frame xy lies in the region (or, with ``keep_unmapped``, off the mapped area)."""
        xy = np.asarray(city_xy, dtype=np.float64).reshape(-1, 2)
        inside = shapely.contains_xy(self.area, xy[:, 0], xy[:, 1])
        if not self.keep_unmapped:
            return inside
        return inside | np.isnan(self.log_map.ground_height_at(xy))


def _one(log: AV2Log, names: list[str], suffix: str, what: str) -> str | None:
    found = sorted(n for n in names if n.endswith(suffix))
    if len(found) > 1:
        raise AV2FormatError(
            log.fs.unstrip_protocol(posixpath.join(log.path, MAP_DIR)), f"{len(found)} {what} files"
        )
    return found[0] if found else None


def map_files(log: AV2Log) -> list[str]:
    """The paths of the log's three map files, or [] when it has no complete ``map/`` folder."""
    folder = posixpath.join(log.path, MAP_DIR)
    if not log.fs.isdir(folder):
        return []
    names = [posixpath.basename(p) for p in log.fs.ls(folder, detail=False)]
    found = [
        _one(log, [n for n in names if n.startswith("log_map_archive_")], ".json", "vector map"),
        _one(log, [n for n in names if "_ground_height_surface_" in n], ".npy", "ground height"),
        _one(log, names, "___img_Sim2_city.json", "Sim2"),
    ]
    if not all(found):
        logger.warning("%s: incomplete map folder (%s), not used", log.url, sorted(names))
        return []
    return [posixpath.join(folder, n) for n in found]


def copy_log_map(log: AV2Log, out_url: str, folder: str) -> int:
    """Copy the log's map files into ``out_url/folder/map/`` (a replay keeps its log's map); returns
    how many were copied (0 without a map)."""
    paths = map_files(log)
    fs, root = resolve(out_url)
    if paths:
        fs.makedirs(join(root, folder, MAP_DIR), exist_ok=True)
    for path in paths:
        with log.fs.open(path, "rb") as src:
            data = src.read()
        fs.pipe_file(join(root, folder, MAP_DIR, posixpath.basename(path)), data)
    return len(paths)


def read_log_map(log: AV2Log) -> LogMap | None:
    """The log's map, or None when it has no ``map/`` folder (or not all three files)."""
    paths = map_files(log)
    if not paths:
        return None
    vector, raster, sim2 = paths

    def read_json(path: str) -> dict:
        try:
            with log.fs.open(path, "rb") as f:
                return json.load(f)
        except (ValueError, UnicodeDecodeError) as err:
            raise AV2FormatError(log.fs.unstrip_protocol(path), f"not valid JSON: {err}") from err

    archive = read_json(vector)
    polygons = []
    for area_id, area in archive.get("drivable_areas", {}).items():
        ring = np.array([[v["x"], v["y"]] for v in area["area_boundary"]], dtype=np.float64)
        if len(ring) >= 3:
            polygons.append(shapely.make_valid(shapely.Polygon(ring)))
        else:
            logger.warning("%s: drivable area %s has %d vertices, skipped", log.url, area_id, len(ring))
    transform = read_json(sim2)
    with log.fs.open(raster, "rb") as f:
        heights = np.load(f).astype(np.float32)
    return LogMap(
        drivable=shapely.union_all(polygons) if polygons else shapely.Polygon(),
        ground_height_m=heights,
        img_R=np.asarray(transform["R"], dtype=np.float64).reshape(2, 2),
        img_t=np.asarray(transform["t"], dtype=np.float64),
        img_scale=float(transform["s"]),
    )
