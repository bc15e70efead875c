"""The learned model for the tools robotics people use.

- `write_foxglove_map`: the learned map as an MCAP file of `visualization_msgs/MarkerArray`
  (Foxglove and RViz draw it): corridors as lines coloured by certainty, nodes as spheres,
  lengths and names as text, in a `map` frame laid out from the learned lengths.
- `model_document` / `write_model_json` / `load_model_json`: the learned POMDP as JSON that
  navigation code can load without growbw. The format (`growbw-pomdp`, version 1) is
  described in `schemas/pomdp.schema.json`: the map, the length bounds and distributions,
  the sensor and actuator models, and the compiled model itself: a table of states
  (place, chain, position, heading, true class on each side) and, per action, the sparse
  transition matrix as CSR (`row_ptr`, `dst`, `probability`, rows are states).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
from referencing import Registry, Resource

from pipeline.errors import ModelError
from pipeline.logs.writer import LogWriter, Marker
from pipeline.model.params import (
    Action,
    LengthBounds,
    ModelParams,
    Outcome,
    Report,
    Sensor,
    SensorClass,
)
from pipeline.results.layout import certainty_colour, learned_layout
from pipeline.model.pomdp import Pomdp, compile_pomdp
from pipeline.tables import atomic_write_text
from pipeline.model.topomap import (
    Heading,
    TopoMap,
    format_key_path,
    map_to_spec,
    parse_map,
    schema_message,
)
from schemas import SCHEMA_DIR

__all__ = [
    "FORMAT",
    "VERSION",
    "write_foxglove_map",
    "model_document",
    "write_model_json",
    "LoadedModel",
    "load_model_json",
]

FORMAT, VERSION = "growbw-pomdp", 1


@cache
def _pomdp_validator() -> jsonschema.protocols.Validator:
    """The validator of `pomdp.schema.json`, which refers to the map's schema beside it."""
    schemas = [json.loads((SCHEMA_DIR / f"{n}.schema.json").read_text()) for n in ("pomdp", "topomap")]
    registry = Registry().with_resources((s["$id"], Resource.from_contents(s)) for s in schemas)
    return jsonschema.validators.validator_for(schemas[0])(schemas[0], registry=registry)


def _colour(probability: float) -> tuple[float, float, float, float]:
    """Red (unsure) to green (sure), as in the report's map picture."""
    return tuple(float(v) for v in certainty_colour(probability))  # type: ignore[return-value]


LENGTH_TEXT = (0.10, 0.45, 0.80, 1.0)
"""Corridor labels in map.mcap: a mid blue, legible on Foxglove's light and dark themes."""
NAME_TEXT = (0.62, 0.28, 0.72, 1.0)
"""Node names: a mid purple, likewise."""
NODE_COLOUR = (0.45, 0.45, 0.50, 1.0)


def write_foxglove_map(path: Path, topomap: TopoMap, corridors: Sequence[Mapping], t_ns: int = 0) -> Path:
    """The learned map as markers on `/growbw/map` in an MCAP file Foxglove opens."""
    rows = {r["corridor"]: r for r in corridors}
    xy = learned_layout(topomap, {c: float(rows[c]["learned_length_m"]) for c in topomap.corridors})
    markers = [
        Marker("nodes", 0, "SPHERE_LIST", tuple(xy[n] for n in topomap.nodes), NODE_COLOUR, 0.6)
    ]
    for k, (name, c) in enumerate(topomap.corridors.items(), start=1):
        row = rows[name]
        markers.append(Marker("corridors", k, "LINE_LIST", (xy[c.start], xy[c.end]), _colour(row["probability"]), 0.3))
        mid = tuple((a + b) / 2 for a, b in zip(xy[c.start], xy[c.end]))
        label = f"{name} {row['learned_length_m']} m ({row['probability']:.2f})"
        markers.append(Marker("lengths", k, "TEXT_VIEW_FACING", (mid,), LENGTH_TEXT, 0.6, label))
    for k, name in enumerate(topomap.nodes):
        markers.append(Marker("names", k, "TEXT_VIEW_FACING", ((xy[name][0] + 0.5, xy[name][1] + 0.5),), NAME_TEXT, 0.5, name))
    with LogWriter(path, "mcap") as log:
        log.markers(t_ns, markers)
    return path


def model_document(pomdp: Pomdp, params: ModelParams) -> dict[str, Any]:
    """The learned POMDP as a JSON-ready mapping (format growbw-pomdp, version 1)."""
    t = pomdp.transitions
    values = pomdp.transition_values(params)
    n = pomdp.n_states
    loc = pomdp.location
    node_names, corridor_names = list(pomdp.topomap.nodes), list(pomdp.topomap.corridors)
    transitions = {}
    for action in Action:
        lo, hi = action * n, (action + 1) * n
        a, b = int(t.row_ptr[lo]), int(t.row_ptr[hi])
        transitions[action.label] = {
            "row_ptr": (t.row_ptr[lo : hi + 1] - a).tolist(),
            "dst": t.dst[a:b].tolist(),
            "probability": values[a:b].tolist(),
        }
    classes = pomdp.state_classes()
    return {
        "format": FORMAT,
        "version": VERSION,
        "map": map_to_spec(pomdp.topomap),
        "corridor_model": pomdp.corridor_model,
        "q": pomdp.q,
        "bounds": {g: {"min_m": b.lmin, "max_m": b.lmax, "open_ended": b.open_ended} for g, b in pomdp.bounds.items()},
        "lengths": {g: np.asarray(p, dtype=float).tolist() for g, p in params.lengths.items()},
        "actions": [a.label for a in Action],
        "outcomes": [o.label for o in Outcome],
        "actuator_model": np.asarray(params.actuator).tolist(),
        "sensors": [s.label for s in Sensor],
        "classes": [c.label for c in SensorClass],
        "reports": [r.label for r in Report],
        "sensor_model": np.asarray(params.sensor).tolist(),
        "states": {
            "count": n,
            "place": [
                node_names[int(pomdp.locations.node[i])] if pomdp.locations.node[i] >= 0 else corridor_names[int(pomdp.locations.corridor[i])]
                for i in loc
            ],
            "chain_m": pomdp.locations.length_m[loc].tolist(),
            "position_m": pomdp.locations.position_m[loc].tolist(),
            "heading": [Heading(int(h)).name for h in pomdp.heading],
            "classes": classes.tolist(),
        },
        "transitions": transitions,
    }


def write_model_json(path: Path, pomdp: Pomdp, params: ModelParams) -> Path:
    atomic_write_text(path, json.dumps(model_document(pomdp, params), separators=(",", ":")) + "\n")
    return path


@dataclass(frozen=True)
class LoadedModel:
    """A model read back: the compiled POMDP, its parameters, and the document's own
    transitions per action (CSR arrays), checked against the recompiled model."""

    pomdp: Pomdp
    params: ModelParams
    document: Mapping[str, Any]

    def transition_matrix(self, action: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row_ptr (S+1,), dst (nnz,), probability (nnz,)) of one action, as stored."""
        t = self.document["transitions"][action]
        return np.asarray(t["row_ptr"]), np.asarray(t["dst"]), np.asarray(t["probability"])


def _skeleton(doc: Any, keep: int = 8) -> Any:
    """The document with long arrays cut short: their structure is what the schema checks
    (in pure Python, slowly); their numbers are checked against the compiled model."""
    if isinstance(doc, dict):
        return {k: _skeleton(v, keep) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_skeleton(v, keep) for v in doc[:keep]]
    return doc


def load_model_json(path: Path) -> LoadedModel:
    """Read a growbw-pomdp document, recompile its model and check they agree."""
    try:
        doc = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ModelError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ModelError(f"{path}: not a JSON document ({err})") from err
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ModelError(f"{path}: not a {FORMAT} document")
    if doc.get("version") != VERSION:
        raise ModelError(f"{path}: {FORMAT} version {doc.get('version')!r}, this growbw reads {VERSION}")
    err = jsonschema.exceptions.best_match(_pomdp_validator().iter_errors(_skeleton(doc)))
    if err is not None:
        raise ModelError(f"{path}: {format_key_path(err.absolute_path)}: {schema_message(err)}")
    topomap = parse_map(doc["map"], source=str(path))
    bounds = {g: LengthBounds(b["min_m"], b["max_m"], b["open_ended"]) for g, b in doc["bounds"].items()}
    pomdp = compile_pomdp(topomap, bounds, q=doc["q"], corridor_model=doc.get("corridor_model", "parallel"))
    params = ModelParams(
        lengths={g: np.asarray(p, dtype=float) for g, p in doc["lengths"].items()},
        sensor=np.asarray(doc["sensor_model"], dtype=float),
        actuator=np.asarray(doc["actuator_model"], dtype=float),
    )
    loaded = LoadedModel(pomdp, params, doc)
    values = pomdp.transition_values(params)
    n = pomdp.n_states
    for action in Action:
        _, dst, probability = loaded.transition_matrix(action.label)
        lo = int(pomdp.transitions.row_ptr[action * n])
        hi = int(pomdp.transitions.row_ptr[(action + 1) * n])
        same = (
            len(dst) == hi - lo
            and np.array_equal(dst, pomdp.transitions.dst[lo:hi])
            and np.allclose(probability, values[lo:hi], rtol=1e-12, atol=0)
        )
        if not same:
            raise ModelError(f"{path}: the {action.label} transitions do not match the model they describe")
    return loaded
