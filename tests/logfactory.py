"""Small real logs for tests, written with the project's own writers (no binary fixtures)."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from pipeline.logs.writer import LogWriter

__all__ = ["NAMES", "STEP_NS", "SONARS", "write_recording", "storage_file", "cut"]

NAMES = {"mcap": "run.mcap", "ros2": "run_ros2", "ros2db3": "run_db3", "ros1": "run.bag"}
STEP_NS = 50_000_000  # 20 Hz odometry
SONARS = (("sonar_left", 0.1, 0.2, math.pi / 2), ("sonar_front", 0.25, 0.0, 0.0), ("sonar_right", 0.1, -0.2, -math.pi / 2))


def write_recording(
    path: Path,
    fmt: str,
    *,
    sensor: str = "laser",
    steps: int = 100,
    beams: int = 91,
    distro: str | None = None,
    odometry: bool = True,
) -> Path:
    """A straight, slightly turning drive: odometry every step, a scan or the three sonars
    every 5th step (none for sensor "none"), mounts on /tf_static first. Deterministic, so
    every format holds the same."""
    with LogWriter(path, fmt, distro=distro) as log:
        mounts = [("base_link", "laser", 0.3, 0.0, 0.0)] + [("base_link", f, x, y, a) for f, x, y, a in SONARS]
        log.static_transforms(0, mounts)
        for i in range(steps):
            t_ns = 1_000_000_000 + i * STEP_NS
            if odometry:
                log.odometry(t_ns, 0.01 * i, 0.001 * i, 0.002 * i, 0.2, 0.04)
            if i % 5:
                continue
            if sensor == "none":
                continue
            if sensor == "laser":
                ranges = 1.0 + np.abs(np.sin(np.arange(beams) * 0.1 + i))
                ranges[::17] = np.inf
                log.laser_scan(t_ns, ranges, -math.pi / 2, math.pi / (beams - 1), 0.05, 8.0)
            else:
                for k, (frame, *_) in enumerate(SONARS):
                    log.sonar_range(t_ns, 0.5 + 0.1 * k + 0.001 * i, f"/{frame}", frame, 0.02, 4.0, 0.5)
    return path


def storage_file(path: Path) -> Path:
    """The file a power cut damages: the log itself, or a bag directory's storage file."""
    if path.is_file():
        return path
    return next(f for f in sorted(path.iterdir()) if f.suffix in (".mcap", ".db3"))


def cut(path: Path, fraction: float) -> None:
    target = storage_file(path)
    os.truncate(target, int(target.stat().st_size * fraction))
