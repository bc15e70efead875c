"""Stage `discretise`: an ingest directory -> one reports table per log (and counts).

Reads each log's odometry in full (it is small) and its range data from Parquet in
batches, three times over (grid orientation, wall distances, evidence): from disk once,
then from memory if the log's range data decodes to at most `KEEP_BYTES`, else from disk
on every pass, so that the memory does not grow with the number of scans.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from pipeline.discretise import (
    DiscreteReports,
    DiscretiseSettings,
    Odometry,
    RayBatch,
    discretise,
    sonar_rounds,
)
from pipeline.discretise.records import ScanBatch
from pipeline.errors import LogError
from pipeline.model.params import Action, Report
from pipeline.model.traces import Trace, traces_to_table
from pipeline.tables import write_table

__all__ = [
    "DiscretisedLog",
    "discretise_log",
    "discretise_if_needed",
    "discretise_directory",
    "read_odometry",
    "ray_batches",
]

BATCH_ROWS = 2048
KEEP_BYTES = 96 * 2**20
"""A log whose range data decodes to at most this is read from disk once, not three
times; a longer one streams from disk on every pass, in bounded memory."""
SCAN_COLUMNS = [
    "t_ns", "frame_id", "angle_min_rad", "angle_increment_rad", "range_min_m", "range_max_m", "ranges_m",
]


@dataclass(frozen=True)
class DiscretisedLog:
    log_id: str
    reports_path: Path
    trace: Trace
    odometry_scale: float = 1.0

    def counts(self) -> dict[str, dict[str, int]]:
        """Reports per action and, per virtual sensor, per feature."""
        out = {"action": {a.label: int((self.trace.actions == a).sum()) for a in Action}}
        for k, sensor in enumerate(("front", "left", "right")):
            col = self.trace.reports[:, k]
            out[sensor] = {r.label: int((col == r).sum()) for r in Report}
            out[sensor]["no reading"] = int((col < 0).sum())
        out["usable"] = {"yes": int(self.trace.usable.sum()), "no": int((~self.trace.usable).sum())}
        out["odometry"] = {"scale (true m per odometry m)": round(self.odometry_scale, 4)}
        return out


def read_odometry(log_dir: Path) -> Odometry:
    path = log_dir / "odometry.parquet"
    if not path.exists():
        raise LogError(f"{log_dir}: no odometry.parquet (ingest the log first)")
    t = pq.read_table(path, columns=["t_ns", "x_m", "y_m", "yaw_rad"])
    return Odometry.from_arrays(
        t["t_ns"].to_numpy(), t["x_m"].to_numpy(), t["y_m"].to_numpy(), t["yaw_rad"].to_numpy()
    )


def _mounts(log_dir: Path) -> dict[str, tuple[float, float, float]]:
    path = log_dir / "mounts.parquet"
    if not path.exists():
        return {}
    rows = pq.read_table(path).to_pylist()
    return {r["frame_id"]: (r["x_m"], r["y_m"], r["yaw_rad"]) for r in rows}


def _scans(batch: pa.RecordBatch, mounts: dict, first_id: int) -> ScanBatch:
    """A batch of laser scans as the compiled discretiser reads it (no per-beam copies)."""
    ranges = batch.column("ranges_m")
    counts = pc.list_value_length(ranges).to_numpy(zero_copy_only=False).astype(np.int64)
    flat = pc.list_flatten(ranges).to_numpy(zero_copy_only=False)
    frames = batch.column("frame_id").to_pylist()
    mount = np.array([mounts.get(f, (0.0, 0.0, 0.0)) for f in frames], dtype=float).reshape(-1, 3)
    column = lambda name: batch.column(name).to_numpy(zero_copy_only=False)  # noqa: E731
    return ScanBatch(
        t_ns=column("t_ns").astype(np.int64), origin_x_m=mount[:, 0], origin_y_m=mount[:, 1],
        mount_yaw_rad=mount[:, 2], angle_min_rad=column("angle_min_rad"),
        angle_increment_rad=column("angle_increment_rad"), range_min_m=column("range_min_m"),
        range_max_m=column("range_max_m"), counts=counts, ranges_m=flat, first_id=first_id,
    )


def _scan_rays_reference(batch: pa.RecordBatch, mounts: dict, first_id: int) -> RayBatch:
    """A batch of laser scans as rays, by numpy: the discretise benchmark's baseline."""
    ranges = batch.column("ranges_m")
    counts = pc.list_value_length(ranges).to_numpy(zero_copy_only=False).astype(np.int64)
    flat = pc.list_flatten(ranges).to_numpy(zero_copy_only=False).astype(float)
    scan = np.repeat(np.arange(len(counts)) + first_id, counts)
    beam = np.arange(len(flat)) - np.repeat(np.cumsum(counts) - counts, counts)
    rep = lambda name: np.repeat(batch.column(name).to_numpy(zero_copy_only=False), counts)  # noqa: E731
    frames = batch.column("frame_id").to_pylist()
    mount = np.array([mounts.get(f, (0.0, 0.0, 0.0)) for f in frames]).reshape(-1, 3)
    angle = rep("angle_min_rad").astype(float) + beam * rep("angle_increment_rad").astype(float)
    rmin, rmax = rep("range_min_m").astype(float), rep("range_max_m").astype(float)
    valid = np.isfinite(flat) & (flat >= rmin) & (flat < rmax)
    return RayBatch(
        t_ns=rep("t_ns").astype(np.int64),
        origin_x_m=np.repeat(mount[:, 0], counts),
        origin_y_m=np.repeat(mount[:, 1], counts),
        angle_rad=angle + np.repeat(mount[:, 2], counts),
        range_m=np.where(valid, flat, np.nan),
        max_range_m=rmax,
        scan=scan,
        laser=True,
    )


def _sonar_rays(batch: pa.RecordBatch, mounts: dict, first_id: int) -> RayBatch:
    frames = batch.column("frame_id").to_pylist()
    mount = np.array([mounts.get(f, (0.0, 0.0, 0.0)) for f in frames]).reshape(-1, 3)
    r = batch.column("range_m").to_numpy(zero_copy_only=False).astype(float)
    rmin = batch.column("min_range_m").to_numpy(zero_copy_only=False).astype(float)
    rmax = batch.column("max_range_m").to_numpy(zero_copy_only=False).astype(float)
    valid = np.isfinite(r) & (r >= rmin) & (r < 0.999 * rmax)
    return RayBatch(
        t_ns=batch.column("t_ns").to_numpy(zero_copy_only=False).astype(np.int64),
        origin_x_m=mount[:, 0],
        origin_y_m=mount[:, 1],
        angle_rad=mount[:, 2],
        range_m=np.where(valid, r, np.nan),
        max_range_m=rmax,
        scan=sonar_rounds(np.unique(frames, return_inverse=True)[1]) + first_id,
        laser=False,
    )


BATCH_RAYS = 1 << 20
"""Rays a batch at most (a ray takes about 80 bytes while a batch is converted)."""


def _batch_rows(table: pq.ParquetFile) -> int:
    """BATCH_ROWS, or fewer when the scans are wide: BATCH_RAYS rays a batch on average."""
    meta = table.metadata
    leaf = next((k for k in range(meta.num_columns) if meta.schema.column(k).path.startswith("ranges_m.")), None)
    if leaf is None or not meta.num_rows:
        return BATCH_ROWS
    beams = sum(meta.row_group(g).column(leaf).num_values for g in range(meta.num_row_groups))
    return max(1, min(BATCH_ROWS, BATCH_RAYS * meta.num_rows // max(beams, 1)))


def ray_batches(log_dir: Path, reference: bool = False) -> Callable[[], Iterator[RayBatch | ScanBatch]]:
    """A function returning a fresh stream of the log's rays (laser if any, else sonar);
    `reference`: laser scans expanded by the numpy baseline, read from disk on every pass
    as before the compiled discretiser."""
    mounts = _mounts(log_dir)
    scans, sonar = log_dir / "scans.parquet", log_dir / "ranges.parquet"
    if scans.exists() and pq.ParquetFile(scans).metadata.num_rows > 0:
        path, convert, columns = scans, _scan_rays_reference if reference else _scans, SCAN_COLUMNS
    elif sonar.exists() and pq.ParquetFile(sonar).metadata.num_rows > 0:
        path, convert, columns = sonar, _sonar_rays, None
    else:
        raise LogError(f"{log_dir}: no range data (scans.parquet or ranges.parquet)")

    kept: list[RayBatch | ScanBatch] | None = None  # the whole log, if it fits in KEEP_BYTES

    def stream() -> Iterator[RayBatch | ScanBatch]:
        nonlocal kept
        if kept is not None:
            yield from kept
            return
        first, size = 0, 0
        held: list[RayBatch | ScanBatch] | None = None if reference else []
        table = pq.ParquetFile(path)
        for batch in table.iter_batches(batch_size=_batch_rows(table), columns=columns):
            rays = convert(batch, mounts, first)
            first += batch.num_rows
            size += batch.nbytes
            if held is not None:
                held = held if size <= KEEP_BYTES else None
                if held is not None:
                    held.append(rays)
            yield rays
        kept = held

    return stream


REPORTS_FORMAT = 3
"""Bumped when the reports table's columns change (2: `odometer_m` with the turns at their
corners, and `opening_m`; 3: `opening_m` for corridor-sized openings only), so that tables
made before are made again."""


def _stamp(settings: DiscretiseSettings) -> bytes:
    return f"format {REPORTS_FORMAT}: {settings!r}".encode()


def _or_empty(values: np.ndarray | None) -> np.ndarray:
    return np.zeros(0) if values is None else values


def discretise_log(
    log_dir: Path, log_id: str, settings: DiscretiseSettings | None = None
) -> DiscretisedLog:
    """Discretise one ingested log into `log_dir/reports.parquet`."""
    settings = settings or DiscretiseSettings()
    odometry = read_odometry(log_dir)
    result: DiscreteReports = discretise(odometry, ray_batches(log_dir), settings)
    trace = Trace(
        log_id, result.actions, result.reports, result.t_ns, result.usable,
        _or_empty(result.odometer_m), _or_empty(result.opening_m),
    )
    table = traces_to_table([trace])
    meta = {b"discretiser": _stamp(settings), b"odometry_scale": repr(result.odometry_scale).encode()}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **meta})
    path = write_table(table, log_dir / "reports.parquet")
    return DiscretisedLog(log_id, path, trace, result.odometry_scale)


def discretise_if_needed(
    log_dir: Path, log_id: str, progress: Callable[[str], None] | None = None,
    settings: DiscretiseSettings | None = None,
) -> Path:
    """The log's reports table, made again only if missing or made with other settings."""
    settings = settings or DiscretiseSettings()
    path = log_dir / "reports.parquet"
    if path.exists():
        meta = pq.read_schema(path).metadata or {}
        if meta.get(b"discretiser") == _stamp(settings):
            return path
    if progress is not None:
        progress(f"{log_id}: discretising")
    return discretise_log(log_dir, log_id, settings).reports_path


def discretise_directory(
    ingest_dir: Path, settings: DiscretiseSettings | None = None, log_ids: list[str] | None = None
) -> list[DiscretisedLog]:
    """Discretise every log of an ingest directory (or the given ones)."""
    manifest = ingest_dir / "logs.parquet"
    if not manifest.exists():
        raise LogError(f"{ingest_dir}: not an ingest directory (no logs.parquet; run growbw ingest)")
    listed = pq.read_table(manifest, columns=["log_id"])["log_id"].to_pylist()
    ids = log_ids or list(dict.fromkeys(listed))  # one recording in two containers: once
    return [discretise_log(ingest_dir / log_id, log_id, settings) for log_id in ids]
