"""Parameter server: typed values, change events, bad values change nothing."""

from __future__ import annotations

import pytest

from txrobot.services.exceptions import DuplicateId, InvalidArgument, InvalidParameterValue, UnknownParameter
from txrobot.services.parameters import DEFAULT_LOCATIONS, ParameterService, ParameterSpec, default_parameters
from txrobot.shared.bus import InProcessBus


@pytest.fixture
def bus():
    return InProcessBus()


@pytest.fixture
def params(bus):
    return ParameterService(bus, default_parameters())


async def test_defaults_include_the_named_locations_of_the_map(params):
    locations = (await params.list())["map.locations"]
    assert set(locations) == {"kitchen", "bedroom", "living room", "bathroom", "hallway", "T1", "T2", "T3"}
    assert locations == DEFAULT_LOCATIONS


async def test_set_publishes_the_change(params, bus):
    changes = bus.subscribe("parameter.changed")
    await params.set("heartbeat.timeout", "4.5")
    event = changes.get_nowait()
    assert event.payload == {"name": "heartbeat.timeout", "value": 4.5, "previous": 3.0}
    assert await params.get("heartbeat.timeout") == 4.5


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        pytest.param("heartbeat.timeout", 0, "greater than 0", id="zero-timeout"),
        pytest.param("heartbeat.timeout", "soon", "number", id="not-a-number"),
        pytest.param("map.locations", {"kitchen": {"x_cm": 1}}, "y_cm", id="missing-coordinate"),
        pytest.param("map.locations", {"": {"x_cm": 1, "y_cm": 2}}, "at least 1", id="empty-name"),
        pytest.param("map.locations", {"kitchen": {"x_cm": 1, "y_cm": 2, "z": 3}}, "Extra", id="extra-field"),
    ],
)
async def test_bad_values_are_refused_and_change_nothing(params, bus, name, value, match):
    changes = bus.subscribe("parameter.changed")
    before = await params.list()
    with pytest.raises(InvalidParameterValue, match=match):
        await params.set(name, value)
    assert await params.list() == before
    assert changes.qsize() == 0


async def test_unknown_parameters_are_errors(params):
    with pytest.raises(UnknownParameter):
        await params.get("nope")
    with pytest.raises(UnknownParameter):
        await params.set("nope", 1)


def test_declarations_are_checked(params):
    with pytest.raises(DuplicateId):
        params.declare(ParameterSpec("heartbeat.timeout", float, 1.0))
    with pytest.raises(InvalidArgument, match="name"):
        params.declare(ParameterSpec("Bad Name", float, 1.0))
    with pytest.raises(InvalidParameterValue):
        params.declare(ParameterSpec("robot.count", int, "many"))


async def test_describe_gives_schema_and_value(params):
    described = {d["name"]: d for d in await params.describe()}
    assert described["heartbeat.timeout"]["schema"]["exclusiveMinimum"] == 0
    assert described["heartbeat.timeout"]["value"] == 3.0


async def test_get_returns_a_copy(params):
    locations = await params.get("map.locations")
    locations.clear()
    assert await params.get("map.locations")
