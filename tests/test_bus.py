"""Wildcard matching of topics.

The bus behaviours themselves (ordering, bounded queues, cleanup, request/reply) are
in ``test_bus_conformance.py``, run against every backend.
"""

from __future__ import annotations

import pytest

from txrobot.shared.bus import matches


@pytest.mark.parametrize(
    ("pattern", "topic", "expected"),
    [
        pytest.param("resource.offline", "resource.offline", True, id="exact"),
        pytest.param("resource.*", "resource.offline", True, id="star-one-segment"),
        pytest.param("resource.*", "resource", False, id="star-needs-a-segment"),
        pytest.param("resource.*", "resource.a.b", False, id="star-only-one"),
        pytest.param("robot.**", "robot", True, id="double-star-zero"),
        pytest.param("robot.**", "robot.loomo-1.task.start", True, id="double-star-many"),
        pytest.param("robot.*.task.result", "robot.loomo-1.task.result", True, id="star-in-middle"),
        pytest.param("**", "anything.at.all", True, id="everything"),
        pytest.param("resource.offline", "resource.online", False, id="different"),
    ],
)
def test_wildcard_matching(pattern, topic, expected):
    assert matches(pattern, topic) is expected
