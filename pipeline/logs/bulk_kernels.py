"""Compiled loops of the bulk MCAP path: records found in a chunk's bytes, the usual
messages' fields read from them, and the physics checks over a batch of rows.

Each kernel is the loop of one per-message function, run over every message of a batch
at once and strict in the same way: `pipeline.logs.wire` for the fields (a message a
reader there would decline is declined here too, and more: a frame name that is not
ASCII, which the per-message path then reads), `pipeline.logs.physics` for the checks
(the same comparisons in the same order, in the same float width). Offsets are int64;
a message is `buf[start : start + length]` of its chunk's uncompressed bytes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "scan_records",
    "odometry_fields",
    "laser_fields",
    "range_fields",
    "gather_bytes",
    "gather_ranges",
    "laser_problems",
    "range_problems",
    "stamp_checks",
    "odometry_checks",
    "batch_cuts",
]

_MESSAGE = 5  # the MCAP opcode of a Message record
_NS = 1_000_000_000


@njit(cache=True)
def _u16(buf: np.ndarray, at: int) -> int:
    return int(np.int64(buf[at]) | (np.int64(buf[at + 1]) << 8))


@njit(cache=True)
def _u32(buf: np.ndarray, at: int) -> int:
    return int(np.int64(buf[at]) | (np.int64(buf[at + 1]) << 8) | (np.int64(buf[at + 2]) << 16) | (np.int64(buf[at + 3]) << 24))


@njit(cache=True)
def _u64(buf: np.ndarray, at: int) -> np.uint64:
    value = np.uint64(0)
    for k in range(8):
        value |= np.uint64(buf[at + k]) << np.uint64(8 * k)
    return value


@njit(cache=True)
def _size(buf: np.ndarray, at: int) -> int:
    """A uint64 length, or -1 past 2**63 (no record is that long)."""
    if buf[at + 7] >= 128:
        return -1
    return int(np.int64(_u64(buf, at)))


@njit(cache=True)
def _f64(buf: np.ndarray, at: int) -> float:
    return buf[at : at + 8].view(np.float64)[0]


@njit(cache=True)
def _f32(buf: np.ndarray, at: int) -> np.float32:
    return buf[at : at + 4].view(np.float32)[0]


@njit(cache=True, nogil=True)
def scan_records(buf: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """The Message records of a chunk's uncompressed bytes: channel ids, log times
    (uint64), data starts and lengths, and whether the chunk is plain: only Message
    records, each whole and of at least its 22 bytes of header, filling the bytes
    exactly. A chunk that is not plain is left to mcap's own reader."""
    n = buf.shape[0]
    cap = n // 31 + 1
    channel = np.empty(cap, np.int64)
    log_time = np.empty(cap, np.uint64)
    start = np.empty(cap, np.int64)
    length = np.empty(cap, np.int64)
    pos = 0
    k = 0
    while pos < n:
        if n - pos < 9 or buf[pos] != _MESSAGE:
            return channel[:k], log_time[:k], start[:k], length[:k], False
        size = _size(buf, pos + 1)
        if size < 22 or size > n - pos - 9:
            return channel[:k], log_time[:k], start[:k], length[:k], False
        channel[k] = _u16(buf, pos + 9)
        log_time[k] = _u64(buf, pos + 15)
        start[k] = pos + 9 + 22
        length[k] = size - 22
        k += 1
        pos += 9 + size
    return channel[:k], log_time[:k], start[:k], length[:k], True


@njit(cache=True)
def _align(pos: int, size: int) -> int:
    """CDR alignment, counted from the end of the 4-byte encapsulation (`wire._cdr_align`)."""
    return 4 + ((pos - 4 + size - 1) & -size)


@njit(cache=True)
def _cdr_string(buf: np.ndarray, s: int, n: int, pos: int) -> int:
    """The end (relative to the message start `s`) of the CDR string at `pos`, or -1 where
    `wire._cdr_string` declines it, or where it is not plain ASCII (left to the per-message path)."""
    if pos + 4 > n:
        return -1
    size = _u32(buf, s + pos)
    end = pos + 4 + size
    if size < 1 or end > n or buf[s + end - 1] != 0:
        return -1
    for j in range(s + pos + 4, s + end - 1):
        c = buf[j]
        if c == 0 or c >= 128:
            return -1
    return end


@njit(cache=True)
def _cdr_header(buf: np.ndarray, s: int, n: int) -> tuple[int, int]:
    """(stamp_ns, end of the frame id) of the std_msgs/Header a CDR message starts with;
    end -1 where `wire._cdr_header` declines it."""
    if n < 16 or buf[s] != 0 or buf[s + 1] != 1 or buf[s + 2] != 0 or buf[s + 3] != 0:
        return 0, -1
    sec = _u32(buf, s + 4)
    if sec >= 1 << 31:  # int32
        sec -= 1 << 32
    stamp = sec * _NS + _u32(buf, s + 8)
    return stamp, _cdr_string(buf, s, n, 12)


@njit(cache=True)
def _cdr_end(n: int, end: int) -> bool:
    """A CDR message may end in up to 3 bytes of padding, no more (`wire._cdr_end`)."""
    return end <= n <= end + 3


@njit(cache=True, nogil=True)
def odometry_fields(
    buf: np.ndarray, start: np.ndarray, length: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`wire._odometry_cdr` over many messages: ok (bool), stamp_ns, the two frame names'
    (start, length) as shape (n, 4), and x, y, yaw, vx, wz as shape (5, n) float64."""
    m = start.shape[0]
    ok = np.zeros(m, np.bool_)
    stamp = np.zeros(m, np.int64)
    names = np.zeros((m, 4), np.int64)
    values = np.zeros((5, m), np.float64)
    for i in range(m):
        s, n = start[i], length[i]
        stamp_ns, end = _cdr_header(buf, s, n)
        if end < 0:
            continue
        child_at = _align(end, 4)
        child_end = _cdr_string(buf, s, n, child_at)
        if child_end < 0:
            continue
        pos = _align(child_end, 8)
        if not _cdr_end(n, pos + 680):
            continue
        at = s + pos
        qx, qy, qz, qw = _f64(buf, at + 24), _f64(buf, at + 32), _f64(buf, at + 40), _f64(buf, at + 48)
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        if not math.isfinite(qx + qy + qz + qw):
            yaw = math.nan
        ok[i] = True
        stamp[i] = stamp_ns
        names[i, 0], names[i, 1] = s + 16, end - 17
        names[i, 2], names[i, 3] = s + child_at + 4, child_end - child_at - 5
        values[0, i] = _f64(buf, at)
        values[1, i] = _f64(buf, at + 8)
        values[2, i] = yaw
        values[3, i] = _f64(buf, at + 344)
        values[4, i] = _f64(buf, at + 384)
    return ok, stamp, names, values, np.zeros(0, np.int64), np.zeros(0, np.int64)


@njit(cache=True, nogil=True)
def laser_fields(
    buf: np.ndarray, start: np.ndarray, length: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`wire._laser_cdr` over many messages: ok, stamp_ns, the frame's (start, length) as
    shape (n, 2), angle_min, angle_increment, range_min, range_max as shape (4, n)
    float32, and the ranges' starts in `buf` and counts."""
    m = start.shape[0]
    ok = np.zeros(m, np.bool_)
    stamp = np.zeros(m, np.int64)
    names = np.zeros((m, 2), np.int64)
    values = np.zeros((4, m), np.float32)
    beams_at = np.zeros(m, np.int64)
    beams = np.zeros(m, np.int64)
    for i in range(m):
        s, n = start[i], length[i]
        stamp_ns, end = _cdr_header(buf, s, n)
        if end < 0:
            continue
        pos = _align(end, 4)
        if pos + 32 > n:
            continue
        count = _u32(buf, s + pos + 28)
        at = s + pos
        pos += 32
        if pos + 4 * count + 4 > n:
            continue
        intensities = _u32(buf, s + pos + 4 * count)
        if not _cdr_end(n, pos + 4 * count + 4 + 4 * intensities):
            continue
        ok[i] = True
        stamp[i] = stamp_ns
        names[i, 0], names[i, 1] = s + 16, end - 17
        values[0, i] = _f32(buf, at)
        values[1, i] = _f32(buf, at + 8)
        values[2, i] = _f32(buf, at + 20)
        values[3, i] = _f32(buf, at + 24)
        beams_at[i] = s + pos
        beams[i] = count
    return ok, stamp, names, values, beams_at, beams


@njit(cache=True, nogil=True)
def range_fields(
    buf: np.ndarray, start: np.ndarray, length: np.ndarray, variance: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`wire._range_cdr` over many messages: ok, stamp_ns, the frame's (start, length) as
    shape (n, 2), and range, min_range, max_range, field_of_view as shape (4, n) float32.
    `variance`: per message, whether its definition has Range.variance (Iron on)."""
    m = start.shape[0]
    ok = np.zeros(m, np.bool_)
    stamp = np.zeros(m, np.int64)
    names = np.zeros((m, 2), np.int64)
    values = np.zeros((4, m), np.float32)
    for i in range(m):
        s, n = start[i], length[i]
        stamp_ns, end = _cdr_header(buf, s, n)
        if end < 0:
            continue
        pos = _align(end + 1, 4)  # radiation_type (uint8), then float32s
        if pos + 16 > n or not _cdr_end(n, pos + (20 if variance[i] else 16)):
            continue
        at = s + pos
        ok[i] = True
        stamp[i] = stamp_ns
        names[i, 0], names[i, 1] = s + 16, end - 17
        values[0, i] = _f32(buf, at + 12)
        values[1, i] = _f32(buf, at + 4)
        values[2, i] = _f32(buf, at + 8)
        values[3, i] = _f32(buf, at)
    return ok, stamp, names, values, np.zeros(0, np.int64), np.zeros(0, np.int64)


@njit(cache=True, nogil=True)
def gather_bytes(buf: np.ndarray, start: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pieces of `buf` one after another, with their int32 offsets (an Arrow string array's buffers)."""
    m = start.shape[0]
    offsets = np.zeros(m + 1, np.int32)
    for i in range(m):
        offsets[i + 1] = offsets[i] + length[i]
    out = np.empty(offsets[m], np.uint8)
    for i in range(m):
        at, begin = offsets[i], start[i]
        for j in range(length[i]):
            out[at + j] = buf[begin + j]
    return offsets, out


@njit(cache=True, nogil=True)
def gather_ranges(buf: np.ndarray, start: np.ndarray, count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The float32 ranges of many scans as one buffer (their bytes copied, NaN payloads and
    all), with int32 offsets."""
    offsets, values = gather_bytes(buf, start, 4 * count)
    return offsets // 4, values.view(np.float32)


@njit(cache=True, nogil=True)
def laser_problems(values: np.ndarray, buf: np.ndarray, beams_at: np.ndarray, beams: np.ndarray) -> np.ndarray:
    """`physics._laser_problem` of each scan, as the index (1-7) of its reason in
    `physics.LASER_REASONS`, 0 where it passes."""
    m = beams.shape[0]
    codes = np.zeros(m, np.int8)
    for i in range(m):
        angle_min, increment, low, high = values[0, i], values[1, i], values[2, i], values[3, i]
        if beams[i] == 0:
            codes[i] = 1
        elif not (math.isfinite(angle_min) and math.isfinite(increment)):
            codes[i] = 2
        elif increment == 0.0:
            codes[i] = 3
        elif not (math.isfinite(low) and math.isfinite(high)):
            codes[i] = 4
        elif low < 0.0:
            codes[i] = 5
        elif low > high:
            codes[i] = 6
        else:
            ranges = buf[beams_at[i] : beams_at[i] + 4 * beams[i]].view(np.float32)
            codes[i] = 7
            for b in ranges:
                if low <= b <= high:
                    codes[i] = 0
                    break
    return codes


@njit(cache=True, nogil=True)
def range_problems(values: np.ndarray) -> np.ndarray:
    """`physics._range_problem` of each echo, as the index (1-3) of its reason in
    `physics.RANGE_REASONS`, 0 where it passes."""
    m = values.shape[1]
    codes = np.zeros(m, np.int8)
    for i in range(m):
        range_m, low, high, field = values[0, i], values[1, i], values[2, i], values[3, i]
        if not (math.isfinite(low) and math.isfinite(high) and math.isfinite(field)):
            codes[i] = 1
        elif low > high:
            codes[i] = 2
        elif math.isnan(range_m) or range_m < 0.0:
            codes[i] = 3
    return codes


@njit(cache=True, nogil=True)
def stamp_checks(codes: np.ndarray, topic: np.ndarray, t_ns: np.ndarray, last_ns: np.ndarray, stamp_code: int) -> None:
    """Mark `stamp_code` where a row that passed its other checks has a stamp that does not
    exceed the last kept on its topic; `last_ns` (per topic) is carried in and out."""
    for i in range(codes.shape[0]):
        if codes[i] != 0:
            continue
        k = topic[i]
        if t_ns[i] <= last_ns[k]:
            codes[i] = stamp_code
        else:
            last_ns[k] = t_ns[i]


@njit(cache=True, nogil=True)
def odometry_checks(
    topic: np.ndarray,
    t_ns: np.ndarray,
    values: np.ndarray,
    last_ns: np.ndarray,
    state: np.ndarray,
    state_t_ns: np.ndarray,
    max_speed_mps: float,
    slack_m: float,
    stamp_code: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`Physics.check` and `Physics._continued` of each odometry row, in order: codes (1
    not finite, `stamp_code`), the kept rows' x and y written into `values` (shifted where
    a jump was taken out), and the jumps as (row, dx, dy). `state` per topic: x, y,
    shift x, shift y of the last kept pose; `state_t_ns` its stamp; both carried in and out."""
    m = topic.shape[0]
    codes = np.zeros(m, np.int8)
    jump_rows = np.zeros(m, np.int64)
    jump_steps = np.zeros((m, 2), np.float64)
    jumps = 0
    for i in range(m):
        x, y = values[0, i], values[1, i]
        if not math.isfinite(x + y + values[2, i] + values[3, i] + values[4, i]):
            codes[i] = 1
            continue
        k = topic[i]
        t = t_ns[i]
        if t <= last_ns[k]:
            codes[i] = stamp_code
            continue
        x_m, y_m = x + state[k, 2], y + state[k, 3]
        dx, dy = x_m - state[k, 0], y_m - state[k, 1]
        allowed_m = max_speed_mps * (t - state_t_ns[k]) * 1e-9 + slack_m
        if dx * dx + dy * dy > allowed_m * allowed_m:
            state[k, 2] -= dx
            state[k, 3] -= dy
            x_m, y_m = state[k, 0], state[k, 1]
            jump_rows[jumps] = i
            jump_steps[jumps, 0], jump_steps[jumps, 1] = dx, dy
            jumps += 1
        state_t_ns[k] = t
        state[k, 0], state[k, 1] = x_m, y_m
        if state[k, 2] != 0.0 or state[k, 3] != 0.0:
            values[0, i], values[1, i] = x_m, y_m
        last_ns[k] = t
    return codes, jump_rows[:jumps], jump_steps[:jumps]


@njit(cache=True, nogil=True)
def batch_cuts(rows_pending: int, values_pending: int, counts: np.ndarray, row_limit: int, value_limit: int) -> np.ndarray:
    """Where the per-message path's column builder would hand over a batch, over `counts`
    (list values of each new row) after `rows_pending` and `values_pending`: the indices
    just past each batch's last row."""
    cuts = np.zeros(counts.shape[0], np.int64)
    found = 0
    rows, values = rows_pending, values_pending
    for i in range(counts.shape[0]):
        rows += 1
        values += counts[i]
        if rows >= row_limit or values >= value_limit:
            cuts[found] = i + 1
            found += 1
            rows, values = 0, 0
    return cuts[:found]
