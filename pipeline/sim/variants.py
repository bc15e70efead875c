"""Building variants: the example buildings drawn the way real ones are (`--building`).

A variant changes how a map and its true lengths are laid out, never the map: the map
still says every corridor is straight, axis-aligned and ends at its nodes. What a real
building adds (`pipeline.sim.features`) is what a learner must cope with:

| variant | what |
|---|---|
| `plain` | today's buildings: straight corridors 1.8-2.4 m wide, small rooms and alcoves |
| `narrow` | corridors 1.1 m wide whose walls curve (a centre line bowed by 0.15-0.4 m) |
| `bends` | diagonal bends at corners (the corner cut by a passage 1.5-3 m from the node) and open areas of 3-6 m beside corners and dead ends |
| `rooms` | rooms of 3-5 m behind every opening (no alcoves), for a robot that visits them |
| `real` | all of the above at once |
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pipeline.errors import GrowbwError
from pipeline.sim.layout import WorldParams

__all__ = ["BuildingVariant", "BUILDINGS", "building_variant"]


@dataclass(frozen=True)
class BuildingVariant:
    """How to lay out a building beyond `WorldParams`: curved corridors (sagitta range,
    corridors at least `curve_min_length_m` long), diagonal bends at corners and open
    areas beside nodes (probability per eligible node, and sizes)."""

    name: str
    description: str
    params: WorldParams = field(default_factory=WorldParams)
    sagitta_m: tuple[float, float] = (0.0, 0.0)
    curve_min_length_m: float = 4.0
    bend_probability: float = 0.0
    bend_cut_m: tuple[float, float] = (1.5, 3.0)
    open_probability: float = 0.0
    open_size_m: tuple[float, float] = (3.0, 6.0)

    @property
    def plain(self) -> bool:
        """Whether it adds nothing to `WorldParams` (rectangles only, drawn as before)."""
        return self.sagitta_m[1] <= 0 and self.bend_probability <= 0 and self.open_probability <= 0


_NARROW = {"params": WorldParams(corridor_width_m=(1.1, 1.1), door_width_m=(0.8, 0.9)), "sagitta_m": (0.15, 0.4)}
_BENDS = {"bend_probability": 0.7, "open_probability": 0.5}
_ROOMS = WorldParams(room_depth_m=(3.0, 5.0), room_width_m=(3.0, 5.0), alcove_probability=0.0)

BUILDINGS: dict[str, BuildingVariant] = {
    v.name: v
    for v in (
        BuildingVariant("plain", "straight corridors 1.8-2.4 m wide, small rooms and alcoves"),
        BuildingVariant("narrow", "corridors 1.1 m wide with curved walls", **_NARROW),
        BuildingVariant("bends", "diagonal bends and open areas at corners, not on the map", **_BENDS),
        BuildingVariant("rooms", "rooms of 3-5 m behind every opening", params=_ROOMS),
        BuildingVariant(
            "real",
            "all at once: 1.1 m curved corridors, diagonal bends, open areas, big rooms",
            params=WorldParams(corridor_width_m=(1.1, 1.1), door_width_m=(0.8, 0.9), room_depth_m=(3.0, 5.0), room_width_m=(3.0, 5.0), alcove_probability=0.0),
            sagitta_m=_NARROW["sagitta_m"],
            **_BENDS,
        ),
    )
}


def building_variant(name: str) -> BuildingVariant:
    """The variant of that name; a one-line error naming the known ones otherwise."""
    if name not in BUILDINGS:
        raise GrowbwError(f"--building: {name!r} is not one of {', '.join(BUILDINGS)}")
    return BUILDINGS[name]
