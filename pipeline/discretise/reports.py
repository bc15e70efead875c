"""Assembling each step's front, left and right reports, and its usability."""

from __future__ import annotations

import numpy as np

from pipeline.discretise import time_kernels
from pipeline.discretise.evidence import Evidence
from pipeline.discretise.openings import openings, size_of
from pipeline.discretise.records import DiscreteReports, Motion
from pipeline.discretise.settings import DiscretiseSettings
from pipeline.model.params import Action, Report
from pipeline.model.traces import NO_READING

__all__ = ['make_reports', 'make_reports_loops']


def make_reports(motion: Motion, evidence: Evidence) -> DiscreteReports:
    """Assemble each step's front, left and right reports, and its usability: a side's
    wall or nothing over the step's metre, the widest opening attached near its middle
    sized, the front's nearest feature; the per-step loops compiled (`time_kernels`)."""
    st = evidence.settings
    reports, opening_m, widest, segment_start_m = _blank(motion)
    first = np.searchsorted(motion.step_segment, np.arange(motion.n_segments + 1))
    # sides: a turn step starts its segment at s = 0, where the robot stands at the node
    for side in (0, 1):
        col = 1 + side
        codes = reports[:, col].copy()
        time_kernels.side_wall_codes(
            evidence.open_count[side], evidence.closed_count[side], evidence.offset, evidence.n_bins,
            evidence.s_lo, motion.step_segment, motion.step_s_m, st.motion.step_m, st.side.bin_m,
            st.side.wall_fraction, int(Report.WALL), int(Report.NOTHING), codes,
        )
        reports[:, col] = codes
        for seg in range(motion.n_segments):
            if first[seg] < first[seg + 1]:
                in_seg = np.arange(first[seg], first[seg + 1])
                _attach_openings(evidence, side, seg, in_seg, motion.step_s_m[in_seg], reports, widest, opening_m, segment_start_m[seg])
    _front_reports(motion, evidence, reports)
    open_area = time_kernels.open_area_steps(
        evidence.open_count, evidence.closed_count, evidence.offset, evidence.n_bins, evidence.s_lo,
        evidence.wall_m, motion.step_action == Action.FORWARD, motion.step_segment, motion.step_s_m,
        st.side.bin_m, st.usable.open_area_m,
    )
    usable = _usable_from(motion, open_area, st)
    return DiscreteReports(
        motion.step_t_ns, motion.step_action, reports, usable,
        odometer_m=motion.step_odometer_m, opening_m=opening_m,
    )


def make_reports_loops(motion: Motion, evidence: Evidence) -> DiscreteReports:
    """`make_reports` as Python loops over the steps (the reference's; the same reports)."""
    st = evidence.settings
    reports, opening_m, widest, segment_start_m = _blank(motion)
    # sides: a turn step starts its segment at s = 0, where the robot stands at the node
    for side in (0, 1):
        col = 1 + side
        for seg in range(motion.n_segments):
            lo, n = evidence.offset[seg], evidence.n_bins[seg]
            oc = evidence.open_count[side, lo : lo + n]
            cc = evidence.closed_count[side, lo : lo + n]
            in_seg = np.flatnonzero(motion.step_segment == seg)
            if len(in_seg) == 0:
                continue
            s_steps = motion.step_s_m[in_seg]
            s0 = evidence.s_lo[seg]
            for i, s in zip(in_seg.tolist(), s_steps.tolist()):
                a = int(np.floor((s - 0.5 * st.motion.step_m - s0) / st.side.bin_m))
                b = int(np.ceil((s + 0.5 * st.motion.step_m - s0) / st.side.bin_m))
                o, c = oc[max(a, 0) : max(b, 0)], cc[max(a, 0) : max(b, 0)]
                observed = (o + c) > 0
                if not len(observed) or observed.mean() < 0.3:
                    continue
                closed_share = (c[observed] > o[observed]).mean()
                reports[i, col] = Report.WALL if closed_share >= st.side.wall_fraction else Report.NOTHING
            _attach_openings(evidence, side, seg, in_seg, s_steps, reports, widest, opening_m, segment_start_m[seg])
    _front_reports(motion, evidence, reports)
    usable = _usable_loops(motion, evidence, reports)
    return DiscreteReports(
        motion.step_t_ns, motion.step_action, reports, usable,
        odometer_m=motion.step_odometer_m, opening_m=opening_m,
    )


def _blank(motion: Motion) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """No reading at any step yet, no opening's middle, no width; each segment's start."""
    k = motion.n_steps
    starts = _segment_starts(motion) if motion.segment_odometer_m is None else motion.segment_odometer_m
    return np.full((k, 3), NO_READING, dtype=np.int8), np.full(k, np.nan), np.zeros(k), starts


def _attach_openings(
    evidence: Evidence, side: int, seg: int, in_seg: np.ndarray, s_steps: np.ndarray,
    reports: np.ndarray, widest: np.ndarray, opening_m: np.ndarray, segment_start_m: float,
) -> None:
    """A segment's openings on one side, each sized at the step nearest its middle (if near
    enough; the widest wins a step), and the odometer of the middle of the widest one wider
    than a door (a crossing corridor's mouth)."""
    st = evidence.settings
    lo, n = evidence.offset[seg], evidence.n_bins[seg]
    s0 = evidence.s_lo[seg]
    best: dict[int, float] = {}
    oc, cc = evidence.open_count[side, lo : lo + n], evidence.closed_count[side, lo : lo + n]
    for start, stop in openings(oc, cc, st.side.bin_m, st.size.min_opening_m):
        centre = s0 + 0.5 * (start + stop)
        extent = stop - start
        nearest = int(np.argmin(np.abs(s_steps - centre)))
        if abs(s_steps[nearest] - centre) > st.side.attach_m:
            continue
        step = int(in_seg[nearest])
        if extent > best.get(step, 0.0):
            best[step] = extent
            reports[step, 1 + side] = size_of(extent, st)
        if extent > st.size.small_max_m and extent > widest[step]:  # wider than a door: a corridor's mouth
            widest[step] = extent
            opening_m[step] = segment_start_m + centre


def _front_reports(motion: Motion, evidence: Evidence, reports: np.ndarray) -> None:
    """Each step's front report: the front feature nearest it in its segment, if near enough."""
    if not evidence.front_segment:
        return
    st = evidence.settings
    fseg = np.concatenate(evidence.front_segment)
    fs = np.concatenate(evidence.front_s)
    fc = np.concatenate(evidence.front_code)
    order = np.lexsort((fs, fseg))
    fseg, fs, fc = fseg[order], fs[order], fc[order]
    for i in range(motion.n_steps):
        seg, s = motion.step_segment[i], motion.step_s_m[i]
        lo, hi = np.searchsorted(fseg, seg), np.searchsorted(fseg, seg, side="right")
        if lo == hi:
            continue
        d = np.abs(fs[lo:hi] - s)
        j = int(np.argmin(d))
        if d[j] <= st.front.front_match_m:
            reports[i, 0] = fc[lo + j]


def _segment_starts(motion: Motion) -> np.ndarray:
    """The odometer where each segment starts: 0 for the first, the turn for the others."""
    starts = np.zeros(max(motion.n_segments, 1))
    turns = np.flatnonzero(motion.step_action != Action.FORWARD)
    starts[motion.step_segment[turns]] = motion.step_odometer_m[turns]
    return starts


def _usable_loops(motion: Motion, evidence: Evidence, reports: np.ndarray) -> np.ndarray:
    """Steps a corridor map can explain: not in open areas, not driving off the axes."""
    st = evidence.settings
    k = motion.n_steps
    open_area = np.zeros(k, dtype=bool)
    for i in range(k):
        if motion.step_action[i] != Action.FORWARD:
            continue
        seg, s = motion.step_segment[i], motion.step_s_m[i]
        lo, n = evidence.offset[seg], evidence.n_bins[seg]
        a = max(int((s - 1.0 - evidence.s_lo[seg]) / st.side.bin_m), 0)
        b = min(int((s + 1.0 - evidence.s_lo[seg]) / st.side.bin_m), n)
        closed_any = evidence.closed_count[:, lo + a : lo + b].sum(axis=1) > 0
        open_any = evidence.open_count[:, lo + a : lo + b].sum(axis=1) > 0
        far_walls = evidence.wall_m[seg] >= st.usable.open_area_m
        open_area[i] = bool(((~closed_any & open_any) | far_walls).all())
    return _usable_from(motion, open_area, st)


def _usable_from(motion: Motion, open_area: np.ndarray, st: DiscretiseSettings) -> np.ndarray:
    """Usable unless in a long enough run of open-area or of off-axis steps."""
    bad = _runs_at_least(open_area, st.usable.open_area_steps) | _runs_at_least(
        motion.step_off_axis, st.usable.off_axis_steps
    )
    return ~bad


def _runs_at_least(flags: np.ndarray, length: int) -> np.ndarray:
    """Mark runs of True at least `length` long."""
    out = np.zeros_like(flags)
    start = None
    for i, f in enumerate(list(flags) + [False]):
        if f and start is None:
            start = i
        elif not f and start is not None:
            if i - start >= length:
                out[start:i] = True
            start = None
    return out
