"""Pictures of what was learned (matplotlib, PNG and SVG).

- the map drawn to the learned scale: nodes placed from the learned lengths and headings
  (loops closed by least squares), corridors labelled with length and probability and
  coloured by certainty, mistakes marked where a truth is given;
- the length distribution of every group; GROW-BW's bounds per Baum-Welch call; the
  belief's entropy along each log.

SVG text stays text (svg.fonttype none) and every drawn element carries an id
(`node:NAME`, `corridor:NAME`, `label:NAME`, `mistake:NAME`), so the pictures can be
checked by what they contain.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import LinearSegmentedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from pipeline.model.topomap import Heading, TopoMap
from pipeline.results.layout import CERTAINTY_COLOURS, certainty_colour, learned_layout
from pipeline.tables import atomic_write_bytes

if TYPE_CHECKING:
    from matplotlib.backend_bases import RendererBase
    from matplotlib.text import Text
    from matplotlib.transforms import Bbox

__all__ = [
    "learned_layout",
    "map_figure",
    "CERTAINTY",
    "certainty_colour",
    "lengths_figure",
    "bounds_figure",
    "entropy_figure",
    "localization_figure",
    "save_figure",
]

plt.rcParams["svg.fonttype"] = "none"
plt.rcParams["svg.hashsalt"] = "growbw"  # the same picture gives the same file


CERTAINTY = LinearSegmentedColormap.from_list("growbw-certainty", list(CERTAINTY_COLOURS))
"""`certainty_colour` as a matplotlib colour map, for the colour bar."""


def _overlaps(box: Bbox, taken: Sequence[Bbox]) -> bool:
    return any(box.overlaps(other) for other in taken)


def _place_labels(
    renderer: RendererBase,
    labels: Sequence[tuple[Text, tuple[float, float], tuple[float, float], tuple[float, float], float]],
    taken: list[Bbox],
) -> None:
    """Move each corridor label to the first spot along its corridor, on either side and
    ever farther off it (then turned level, for a short vertical corridor), where it covers
    no node name and no label placed before it. `labels`: (text, start xy, end xy, unit
    normal, offset) per corridor."""
    for text, (x0, y0), (x1, y1), (nx, ny), offset in labels:
        spots = [
            (rotation, along, side * away)
            for rotation in dict.fromkeys((text.get_rotation(), 0.0))
            for away in (1.0, 2.5, 4.0)
            for along in (0.5, 0.35, 0.65, 0.2, 0.8)
            for side in (1.0, -1.0)
        ]
        box = None
        for rotation, along, away in spots:
            text.set_rotation(rotation)
            text.set_position((x0 + along * (x1 - x0) + away * nx * offset, y0 + along * (y1 - y0) + away * ny * offset))
            box = text.get_window_extent(renderer).expanded(1.04, 1.08)
            if not _overlaps(box, taken):
                break
        else:
            text.set_rotation(spots[0][0])
            text.set_position(((x0 + x1) / 2 + nx * offset, (y0 + y1) / 2 + ny * offset))
            box = text.get_window_extent(renderer)
        taken.append(box)


def map_figure(
    topomap: TopoMap,
    corridors: Sequence[Mapping],
    truth: Mapping[str, int] | None = None,
    title: str | None = None,
    tolerance_m: int = 0,
    issues: Sequence[Mapping] = (),
) -> Figure:
    """The map to the learned scale. `corridors`: rows of the `corridors` table; a corridor
    is marked a mistake when it is off its `truth` by more than `tolerance_m`; `issues`:
    rows of `map_issues`, marked where they are (a ring at a node, or a corridor's middle)."""
    rows = {r["corridor"]: r for r in corridors}
    learned = {name: float(rows[name]["learned_length_m"]) for name in topomap.corridors}
    xy = learned_layout(topomap, learned)
    spans = np.ptp(np.array(list(xy.values())), axis=0) if xy else np.ones(2)
    span = max(float(spans.max()), 1.0)
    tall = float(np.clip((spans[1] + 0.2 * span) / (spans[0] + 0.2 * span), 0.4, 1.6))
    fig, ax = plt.subplots(figsize=(9, 1.2 + 7.0 * tall))  # the building's own proportions
    labels = []
    for name, c in topomap.corridors.items():
        (x0, y0), (x1, y1) = xy[c.start], xy[c.end]
        row = rows[name]
        line = ax.plot([x0, x1], [y0, y1], color=certainty_colour(row["probability"]), lw=4, solid_capstyle="round")[0]
        line.set_gid(f"corridor:{name}")
        wrong = truth is not None and abs(truth[name] - row["learned_length_m"]) > tolerance_m
        label = f"{name} {row['learned_length_m']} m ({row['probability']:.2f})"
        if wrong:
            label += f" true {truth[name]}"
        dx, dy = c.heading.unit
        text = ax.text(
            (x0 + x1) / 2, (y0 + y1) / 2, label, fontsize=7, ha="center", va="center",
            rotation=90 if dx == 0 else 0, color="firebrick" if wrong else "black",
            bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.75},
        )
        text.set_gid(f"label:{name}")
        labels.append((text, (x0, y0), (x1, y1), (-dy, dx), 0.025 * span))
        if wrong:
            mark = ax.plot([(x0 + x1) / 2], [(y0 + y1) / 2], "x", color="firebrick", ms=10, mew=2)[0]
            mark.set_gid(f"mistake:{name}")
    names = []
    for name, node in topomap.nodes.items():
        x, y = xy[name]
        dot = ax.plot([x], [y], "o", color="black", ms=6)[0]
        dot.set_gid(f"node:{name}")
        name_text = ax.text(x + 0.012 * span, y + 0.012 * span, name, fontsize=7, color="#37474f", fontweight="bold")
        name_text.set_gid(f"nodelabel:{name}")
        names.append(name_text)
        for side in node.openings:
            ux, uy = side.unit
            door = ax.plot([x, x + ux * 0.03 * span], [y, y + uy * 0.03 * span], color="steelblue", lw=2)[0]
            door.set_gid(f"door:{name}:{side.name}")
    for issue in issues:
        place, toward = issue["place"], issue.get("heading")
        if place in topomap.nodes:
            x, y = xy[place]
            if toward:
                dx, dy = Heading[toward].unit
                x, y = x + dx * 0.04 * span, y + dy * 0.04 * span
        elif place in topomap.corridors:
            c = topomap.corridors[place]
            x, y = (np.asarray(xy[c.start]) + np.asarray(xy[c.end])) / 2
        else:
            continue
        ring = ax.plot([x], [y], "o", mfc="none", mec="darkorange", ms=16, mew=2.5)[0]
        ring.set_gid(f"issue:{issue['rank']}:{issue['kind']}:{place}")
        ax.text(x, y - 0.035 * span, f"{issue['rank']}: {issue['kind']}", fontsize=7, ha="center",
                color="darkorange")
    key = fig.colorbar(
        ScalarMappable(norm=Normalize(0, 1), cmap=CERTAINTY), ax=ax,
        fraction=0.035, pad=0.02,
    )
    key.set_label("probability of the learned length")
    key.ax.set_gid("colour-key")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    marked = "" if truth is None else f"; x: off the truth by more than {tolerance_m} m"
    mismatch = [i for i in issues if i["kind"] == "map_mismatch"]
    ax.set_title(title or f"{topomap.name}: learned lengths (colour: probability{marked})"
                 + ("\nmap check: this map does not fit the logs (map_mismatch)" if mismatch else ""))
    ax.margins(0.08)
    fig.tight_layout()
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]  # the Agg canvas has one
    ax.apply_aspect()
    _place_labels(renderer, labels, [t.get_window_extent(renderer) for t in names])
    return fig


def lengths_figure(corridor_lengths: Sequence[Mapping], groups: Mapping[str, str]) -> Figure:
    """Each length group's learned distribution as a row of bars on one shared length axis
    (a ridgeline: one axes however many groups, so a building of fifty draws as fast as
    one of five, and lengths compare across rows). `groups`: corridor -> group name."""
    by_group: dict[str, list[Mapping]] = {}
    seen = set()
    for row in corridor_lengths:
        g = groups[row["corridor"]]
        if (g, row["length_m"]) in seen:
            continue
        seen.add((g, row["length_m"]))
        by_group.setdefault(g, []).append(row)
    n = max(len(by_group), 1)
    fig, ax = plt.subplots(figsize=(8, 1.0 + 0.42 * n))
    for k, (group, rows) in enumerate(by_group.items()):
        base = n - 1 - k  # the first group on top
        lengths = [r["length_m"] for r in rows]
        heights = [0.85 * r["probability"] for r in rows]
        colours = ["lightsteelblue" if r["open_ended"] else "steelblue" for r in rows]
        ax.axhline(base, color="0.85", lw=0.6, zorder=0)
        for length, bar in zip(lengths, ax.bar(lengths, heights, bottom=base, width=0.8, color=colours)):
            bar.set_gid(f"length:{group}:{length}")
    ax.set_yticks(range(n))
    ax.set_yticklabels([g if len(g) < 28 else g[:25] + "..." for g in reversed(list(by_group))], fontsize=7)
    ax.set_ylim(-0.2, n)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # lengths are whole metres
    ax.tick_params(axis="x", labelsize=7)
    ax.grid(axis="x", color="0.92", lw=0.6)
    ax.set_axisbelow(True)
    ax.set_xlabel("length (m); pale: that length and longer; bar height: probability (a full row is 1)")
    ax.set_title("Learned length distributions, one row per length group")
    fig.tight_layout()
    return fig


def bounds_figure(rounds: Sequence[Mapping]) -> Figure:
    """GROW-BW's bounds per Baum-Welch call, one line per group (min to max)."""
    groups = list(dict.fromkeys(r["grp"] for r in rounds))
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, g in enumerate(groups):
        rs = [r for r in rounds if r["grp"] == g]
        x = np.array([r["round"] for r in rs]) + (k - len(groups) / 2) * 0.6 / max(len(groups), 1)
        ax.vlines(x, [r["min_m"] for r in rs], [r["max_m"] for r in rs], lw=2, color=plt.get_cmap("tab20")(k % 20), label=g)
    ax.set_xlabel("Baum-Welch call")
    ax.set_ylabel("modelled lengths (m)")
    ax.set_title("GROW-BW's bounds per call")
    if len(groups) <= 20:
        ax.legend(fontsize=6, ncol=2, loc="upper left")
    fig.tight_layout()
    return fig


def entropy_figure(posteriors: Sequence[Mapping], log_names: Mapping[str, str] | None = None) -> Figure:
    """The belief's entropy along each log (bits); gaps where the map explains nothing.
    `log_names`: log_id -> the log's file name, for the legend."""
    log_names = log_names or {}
    fig, ax = plt.subplots(figsize=(8, 3))
    logs = list(dict.fromkeys(r["log_id"] for r in posteriors))
    for log in logs:
        rows = [r for r in posteriors if r["log_id"] == log]
        step = np.array([r["step"] for r in rows])
        ent = np.array([np.nan if r["entropy_bits"] is None else r["entropy_bits"] for r in rows])
        line = ax.plot(step, ent, lw=1, label=log_names.get(log, log[:16]))[0]
        line.set_gid(f"entropy:{log}")
    ax.set_xlabel("step")
    ax.set_ylabel("entropy (bits)")
    ax.set_title("How unsure the robot was of its place")
    if len(logs) <= 8:
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def save_figure(fig: Figure, stem: Path) -> list[Path]:
    """Write `stem.png` and `stem.svg` atomically; close the figure."""
    out = []
    for suffix, dpi in ((".png", 120), (".svg", None)):
        buf = io.BytesIO()
        fig.savefig(buf, format=suffix[1:], dpi=dpi, metadata={"Date": None} if suffix == ".svg" else None)
        path = stem.with_suffix(suffix)
        atomic_write_bytes(path, buf.getvalue())
        out.append(path)
    plt.close(fig)
    return out


def localization_figure(rows: Sequence[Mapping], title: str = "") -> Figure:
    """A log localised: the places of the Viterbi route over the steps, and how unsure the
    online belief was (entropy). `rows`: the `localization` table."""
    steps = np.array([r["step"] for r in rows])
    places = sorted({r["route_place"] for r in rows if r["route_place"] is not None})
    y = {p: k for k, p in enumerate(places)}
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True, height_ratios=(2, 1))
    route = np.array([y.get(r["route_place"], np.nan) for r in rows], dtype=float)
    top.plot(steps, route, ".", ms=3, color="black")[0].set_gid("route")
    top.set_yticks(range(len(places)), places, fontsize=6)
    top.set_ylabel("place on the decoded route")
    ent = np.array([np.nan if r["filter_entropy_bits"] is None else r["filter_entropy_bits"] for r in rows])
    bottom.plot(steps, ent, lw=1)[0].set_gid("filter-entropy")
    bottom.set_ylabel("online belief\nentropy (bits)")
    bottom.set_xlabel("step")
    top.set_title(title or "Localisation")
    fig.tight_layout()
    return fig
