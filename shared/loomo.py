"""The Segway Loomo as the system knows it: its resources, its task kinds and its limits.

This is the one home of what every part says about a Loomo without a
physics engine: the catalogue (:func:`~txrobot.shared.catalogue.default_catalogue`)
builds its resource kinds and task table from it, the robot nodes
(:class:`~txrobot.twin.FakeLoomo`, :class:`~txrobot.twin.SimLoomo`) register
these resources and run these task kinds, and the LLM's answer checks
(:mod:`txrobot.llm.parsing`) use its limits. Each task kind names the schema
of its parameters (``Loomo*Parameters``), which the transaction service
checks on submission and derives the task's timeout from. The twin's physical model
(:mod:`txrobot.twin.spec`) takes its speeds and joint ranges from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal, NamedTuple

from pydantic import AfterValidator, Field, ValidationInfo, field_validator, model_validator
from pydantic_core import PydanticCustomError

from txrobot.shared.models import Sharing
from txrobot.shared.task_parameters import TaskParameters, TaskSite

__all__ = [
    "LOOMO_BAD_USER_RESPONSE",
    "LOOMO_BASE",
    "LOOMO_CALL_FOR_HELP",
    "LOOMO_DISPLAY",
    "LOOMO_DRIVE",
    "LOOMO_HEAD",
    "LOOMO_LIMITS",
    "LOOMO_RESOURCES",
    "LOOMO_ROTATE",
    "LOOMO_ROTATE_HEAD",
    "LOOMO_SENSORS",
    "LOOMO_TALK",
    "LOOMO_TASKS",
    "LOOMO_VOICE",
    "LOOMO_WAIT_FOR_USER_RESPONSE",
    "DRIVE_DETOUR",
    "LoomoDriveParameters",
    "LoomoLimits",
    "LoomoRotateHeadParameters",
    "LoomoRotateParameters",
    "LoomoTalkParameters",
    "LoomoTask",
    "LoomoWaitForUserResponseParameters",
]

# -- resource kinds (thesis 3.2.2) ---------------------------------------------

LOOMO_BASE = "LoomoBase"
LOOMO_VOICE = "LoomoVoice"
LOOMO_HEAD = "LoomoHead"
LOOMO_DISPLAY = "LoomoDisplay"
LOOMO_SENSORS = "LoomoSensors"

#: A Loomo's resources: id suffix (the resource id is ``<robot>-<suffix>``) -> (kind, sharing).
LOOMO_RESOURCES: dict[str, tuple[str, Sharing]] = {
    "base": (LOOMO_BASE, Sharing.EXCLUSIVE),
    "voice": (LOOMO_VOICE, Sharing.EXCLUSIVE),
    "head": (LOOMO_HEAD, Sharing.EXCLUSIVE),
    "display": (LOOMO_DISPLAY, Sharing.EXCLUSIVE),
    "sensors": (LOOMO_SENSORS, Sharing.SHARED),
}

# -- task kinds --------------------------------------------------------------------

LOOMO_DRIVE = "LoomoDrive"
LOOMO_ROTATE = "LoomoRotate"
LOOMO_TALK = "LoomoTalk"
LOOMO_ROTATE_HEAD = "LoomoRotateHead"
LOOMO_WAIT_FOR_USER_RESPONSE = "LoomoWaitForUserResponse"
LOOMO_CALL_FOR_HELP = "LoomoCallForHelp"

# -- events --------------------------------------------------------------------------

#: Published by a Loomo when the user's answer is not the expected one (or there is none).
LOOMO_BAD_USER_RESPONSE = "LoomoBadUserResponseReceived"

# -- limits ------------------------------------------------------------------------------


@dataclass(frozen=True)
class LoomoLimits:
    """Speeds and joint limits of a Loomo (the defaults are the real robot's; sources in ``docs/twin.md``)."""

    drive_speed_cm_s: float = 100.0
    """Linear speed while driving (the limit when driving autonomously indoors)."""
    turn_speed_deg_s: float = 90.0
    """Yaw rate while rotating."""
    seconds_per_word: float = 0.35
    """Speaking time per word of the text-to-speech voice."""
    head_pitch_deg: tuple[float, float] = (-90.0, 180.0)
    """Head pitch range, positive = up."""
    head_yaw_deg: tuple[float, float] = (-150.0, 150.0)
    """Head yaw range, positive = left."""
    default_response_timeout: float = 10.0
    """Seconds a user response is awaited unless the task says otherwise."""
    max_response_timeout_s: float = 600.0
    """Longest user-response wait a task may ask for."""
    head_timeout_s: float = 5.0
    """Seconds the head may take to reach its target."""
    max_coordinate_cm: int = 100_000
    """Largest |x| or |y| of a drive target, in centimetres."""
    max_rotation_deg: int = 3600
    """Largest |degrees| of one rotation of the base."""
    max_speech_chars: int = 500
    """Longest text to speak."""


LOOMO_LIMITS = LoomoLimits()
"""The Loomo's limits."""

DRIVE_DETOUR = 2.0
"""A drive's path may be this much longer than the straight line to its target (walls, furniture)."""

_NAME_CHARS = 200

# -- task parameters ----------------------------------------------------------------------------
#
# One model per task kind: the schema the transaction service checks on submission and the
# duration its timeout is derived from. The robots (twin/_params.py) read the same keys.


def _within(low: float, high: float) -> Any:
    return Field(ge=low, le=high)


Coordinate = Annotated[float, Field(ge=-LOOMO_LIMITS.max_coordinate_cm, le=LOOMO_LIMITS.max_coordinate_cm)]


def _not_blank(text: str) -> str:
    if not text.strip():
        raise ValueError("the text is blank")
    return text


Speech = Annotated[
    str, Field(min_length=1, max_length=LOOMO_LIMITS.max_speech_chars), AfterValidator(_not_blank)
]


class LoomoDriveParameters(TaskParameters):
    """``{"location": NAME}`` (a named location of the map) or ``{"x_cm", "y_cm", "frame"}``.

    ``frame`` is ``"global"`` (map frame, the default) or ``"local"`` (x forward, y left of the robot).
    """

    location: Annotated[str, Field(min_length=1, max_length=_NAME_CHARS)] = None  # type: ignore[assignment]
    x_cm: Coordinate = None  # type: ignore[assignment]
    y_cm: Coordinate = None  # type: ignore[assignment]
    frame: Literal["global", "local"] = None  # type: ignore[assignment]

    @field_validator("location")
    @classmethod
    def _on_the_map(cls, name: str, info: ValidationInfo) -> str:
        locations = (info.context or {}).get("locations")
        if locations is not None and name not in locations:
            known = ", ".join(sorted(locations)) or "none"
            raise PydanticCustomError(
                "unknown_location",
                "unknown location '{location}' (known: {known})",
                {"location": name, "known": known},
            )
        return name

    @model_validator(mode="after")
    def _one_target(self) -> LoomoDriveParameters:
        if self.location is not None:
            mixed = [name for name in ("x_cm", "y_cm", "frame") if getattr(self, name) is not None]
            if mixed:
                raise ValueError(f"give 'location' or coordinates, not both (also got {', '.join(mixed)})")
        elif self.x_cm is None or self.y_cm is None:
            raise ValueError("a drive needs 'location', or 'x_cm' and 'y_cm'")
        return self

    def expected_s(self, site: TaskSite) -> float | None:
        distance = self._distance(site)
        return None if distance is None else distance * DRIVE_DETOUR / LOOMO_LIMITS.drive_speed_cm_s

    def _distance(self, site: TaskSite) -> float | None:
        if self.frame == "local":
            return math.hypot(self.x_cm, self.y_cm)
        goal = site.locations.get(self.location) if self.location is not None else None
        target = (goal["x_cm"], goal["y_cm"]) if goal is not None else (self.x_cm, self.y_cm)
        if site.start is None or target[0] is None:
            return None
        return math.hypot(target[0] - site.start[0], target[1] - site.start[1])


class LoomoRotateParameters(TaskParameters):
    """``{"degrees"}``: positive turns left (counter-clockwise)."""

    degrees: Annotated[float, _within(-LOOMO_LIMITS.max_rotation_deg, LOOMO_LIMITS.max_rotation_deg)]

    def expected_s(self, site: TaskSite) -> float:
        return abs(self.degrees) / LOOMO_LIMITS.turn_speed_deg_s


class LoomoTalkParameters(TaskParameters):
    """``{"text"}``: a non-blank text to speak."""

    text: Speech

    def expected_s(self, site: TaskSite) -> float:
        return len(self.text.split()) * LOOMO_LIMITS.seconds_per_word


class LoomoRotateHeadParameters(TaskParameters):
    """``{"pitch", "yaw"}`` in degrees (pitch up, yaw left positive), within the head's range."""

    pitch: Annotated[float, _within(*LOOMO_LIMITS.head_pitch_deg)]
    yaw: Annotated[float, _within(*LOOMO_LIMITS.head_yaw_deg)]

    def expected_s(self, site: TaskSite) -> float:
        return LOOMO_LIMITS.head_timeout_s


class LoomoWaitForUserResponseParameters(TaskParameters):
    """``{"expected": "yes" | "no", "timeout": seconds}``; another answer, or none in time, fails."""

    exact: ClassVar[bool] = True

    expected: Literal["yes", "no"] = "yes"
    timeout: Annotated[float, Field(gt=0, le=LOOMO_LIMITS.max_response_timeout_s)] = (
        LOOMO_LIMITS.default_response_timeout
    )

    def expected_s(self, site: TaskSite) -> float:
        return self.timeout


class LoomoTask(NamedTuple):
    """One task kind a Loomo runs."""

    resources: tuple[str, ...]
    """The resource kinds it needs."""
    description: str
    """One line of description."""
    parameters: type[TaskParameters]
    """The schema of its parameters."""


#: The tasks a Loomo runs: kind -> resource kinds, description, parameter schema.
LOOMO_TASKS: dict[str, LoomoTask] = {
    LOOMO_DRIVE: LoomoTask(
        (LOOMO_BASE,), "Drive to a named, local or global coordinate.", LoomoDriveParameters
    ),
    LOOMO_ROTATE: LoomoTask((LOOMO_BASE,), "Rotate the base by a number of degrees.", LoomoRotateParameters),
    LOOMO_TALK: LoomoTask((LOOMO_VOICE,), "Speak a text.", LoomoTalkParameters),
    LOOMO_ROTATE_HEAD: LoomoTask(
        (LOOMO_HEAD,), "Turn the head to a pitch and yaw.", LoomoRotateHeadParameters
    ),
    LOOMO_WAIT_FOR_USER_RESPONSE: LoomoTask(
        (LOOMO_DISPLAY,), "Wait on the touchscreen for an answer.", LoomoWaitForUserResponseParameters
    ),
    LOOMO_CALL_FOR_HELP: LoomoTask((LOOMO_VOICE,), "Call for help.", LoomoTalkParameters),
}
