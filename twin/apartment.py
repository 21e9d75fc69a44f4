"""The living-room apartment: walls, doorways and furniture as boxes, in map centimetres.

Ten by ten metres: the living room (south-west), kitchen (south-east),
bedroom (north-west) and bathroom (north-east) open through 1.2 m doorways
onto a north-south hallway in the middle. The named locations are the
parameter server's ``map.locations`` (defaults in :mod:`txrobot.shared.locations`);
the tests prove each lies in free space.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["APARTMENT", "Apartment", "Box", "Room"]


@dataclass(frozen=True)
class Box:
    """An upright box standing on the floor."""

    name: str
    """MJCF geom name (unique)."""
    x_cm: float
    """Centre, map-frame x."""
    y_cm: float
    """Centre, map-frame y."""
    half_x_cm: float
    """Half extent along x."""
    half_y_cm: float
    """Half extent along y."""
    height_cm: float
    """Height above the floor."""

    def contains(self, x_cm: float, y_cm: float) -> bool:
        """Whether a floor point lies inside the box's footprint."""
        return abs(x_cm - self.x_cm) <= self.half_x_cm and abs(y_cm - self.y_cm) <= self.half_y_cm


@dataclass(frozen=True)
class Room:
    """A labelled rectangle of the floor plan (documentation and traces)."""

    name: str
    """Room name, as the named locations use it."""
    x_range_cm: tuple[float, float]
    """West and east bound."""
    y_range_cm: tuple[float, float]
    """South and north bound."""


@dataclass(frozen=True)
class Apartment:
    """A floor plan: bounds, walls, furniture and rooms."""

    width_cm: float
    """Extent along x; the map is [0, width] x [0, depth]."""
    depth_cm: float
    """Extent along y."""
    walls: tuple[Box, ...]
    """Wall segments (doorways are the gaps between them)."""
    furniture: tuple[Box, ...]
    """Obstacles standing in the rooms."""
    rooms: tuple[Room, ...]
    """Room rectangles."""

    @property
    def obstacles(self) -> tuple[Box, ...]:
        """Walls and furniture."""
        return self.walls + self.furniture

    def inside(self, x_cm: float, y_cm: float) -> bool:
        """Whether a point lies within the map's bounds."""
        return 0.0 <= x_cm <= self.width_cm and 0.0 <= y_cm <= self.depth_cm

    def room_at(self, x_cm: float, y_cm: float) -> str | None:
        """The room containing a point, if any."""
        for room in self.rooms:
            (x0, x1), (y0, y1) = room.x_range_cm, room.y_range_cm
            if x0 <= x_cm <= x1 and y0 <= y_cm <= y1:
                return room.name
        return None


_WALL = 5.0  # half thickness
_HEIGHT = 250.0


def _wall(name: str, x0: float, y0: float, x1: float, y1: float) -> Box:
    """A wall along one axis from (x0, y0) to (x1, y1)."""
    return Box(
        name,
        (x0 + x1) / 2,
        (y0 + y1) / 2,
        max(abs(x1 - x0) / 2, _WALL),
        max(abs(y1 - y0) / 2, _WALL),
        _HEIGHT,
    )


def _walls() -> tuple[Box, ...]:
    # The hallway walls (x = 400 and x = 600) have a doorway at y 190..310 and 690..810.
    return (
        _wall("wall_south", -5, 0, 1005, 0),
        _wall("wall_north", -5, 1000, 1005, 1000),
        _wall("wall_west", 0, -5, 0, 1005),
        _wall("wall_east", 1000, -5, 1000, 1005),
        *(
            _wall(f"wall_hall_{side}_{part}", x, y0, x, y1)
            for side, x in (("west", 400.0), ("east", 600.0))
            for part, (y0, y1) in enumerate(((0.0, 190.0), (310.0, 690.0), (810.0, 1000.0)))
        ),
        _wall("wall_living_bedroom", 0, 500, 400, 500),
        _wall("wall_kitchen_bathroom", 600, 500, 1000, 500),
    )


def _furniture() -> tuple[Box, ...]:
    return (
        Box("sofa", 150, 455, 100, 40, 80),
        Box("coffee_table", 120, 340, 40, 25, 45),
        Box("kitchen_counter", 960, 300, 35, 150, 90),
        Box("kitchen_table", 750, 400, 50, 40, 75),
        Box("bed", 100, 850, 95, 80, 50),
        Box("wardrobe", 350, 960, 45, 30, 200),
        Box("bathtub", 940, 840, 50, 150, 60),
        Box("sink", 700, 965, 40, 25, 85),
    )


APARTMENT = Apartment(
    width_cm=1000.0,
    depth_cm=1000.0,
    walls=_walls(),
    furniture=_furniture(),
    rooms=(
        Room("living room", (0, 400), (0, 500)),
        Room("kitchen", (600, 1000), (0, 500)),
        Room("bedroom", (0, 400), (500, 1000)),
        Room("bathroom", (600, 1000), (500, 1000)),
        Room("hallway", (400, 600), (0, 1000)),
    ),
)
"""The apartment of the thesis' figure 3.6 scenario."""
