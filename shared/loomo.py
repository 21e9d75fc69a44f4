"""The Segway Loomo as the system knows it: its resources, its task kinds and its limits.

This is the one home of what every part says about a Loomo without a
physics engine: the catalogue (:func:`~txrobot.shared.catalogue.default_catalogue`)
builds its resource kinds and task table from it, the robot nodes
(:class:`~txrobot.twin.FakeLoomo`, :class:`~txrobot.twin.SimLoomo`) register
these resources and run these task kinds, and the LLM's answer checks
(:mod:`txrobot.llm.parsing`) use its head range. The twin's physical model
(:mod:`txrobot.twin.spec`) takes its speeds and joint ranges from here.
"""

from __future__ import annotations

from dataclasses import dataclass

from txrobot.shared.models import Sharing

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
    "LoomoLimits",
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

#: The tasks a Loomo runs: kind -> (resource kinds it needs, one line of description).
LOOMO_TASKS: dict[str, tuple[tuple[str, ...], str]] = {
    LOOMO_DRIVE: ((LOOMO_BASE,), "Drive to a named, local or global coordinate."),
    LOOMO_ROTATE: ((LOOMO_BASE,), "Rotate the base by a number of degrees."),
    LOOMO_TALK: ((LOOMO_VOICE,), "Speak a text."),
    LOOMO_ROTATE_HEAD: ((LOOMO_HEAD,), "Turn the head to a pitch and yaw."),
    LOOMO_WAIT_FOR_USER_RESPONSE: ((LOOMO_DISPLAY,), "Wait on the touchscreen for an answer."),
    LOOMO_CALL_FOR_HELP: ((LOOMO_VOICE,), "Call for help."),
}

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


LOOMO_LIMITS = LoomoLimits()
"""The Loomo's limits."""
