"""The thesis' figure 3.6 behaviour, built from transactions and triggers.

* a permanent ``PersonDetected`` trigger greets the person (voice only, so
  the patrol keeps driving);
* a patrol over T1, T2, T3 repeats: a permanent trigger re-registers it
  whenever the previous patrol finished or was aborted;
* a ``PersonFall`` event with a position preempts the patrol at high
  priority: drive there, talk, wait for a "yes";
* a bad or missing answer raises ``LoomoBadUserResponseReceived``, whose
  trigger calls for help; then the patrol resumes.

Used by ``txrobot demo`` and by the acceptance test.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "FALL_PRIORITY",
    "GREET_PRIORITY",
    "PATROL_LABEL",
    "PATROL_PRIORITY",
    "figure_3_6_triggers",
    "patrol_transaction",
]

PATROL_LABEL = "patrol"
PATROL_PRIORITY = 1
GREET_PRIORITY = 2
FALL_PRIORITY = 10


def _task(kind: str, **parameters: Any) -> dict[str, Any]:
    return {"kind": kind, "parameters": parameters}


def patrol_transaction(points: tuple[str, ...] = ("T1", "T2", "T3")) -> dict[str, Any]:
    """Drive to each patrol point in order."""
    return {
        "priority": PATROL_PRIORITY,
        "label": PATROL_LABEL,
        "task_lists": [{"tasks": [_task("LoomoDrive", location=p) for p in points]}],
    }


def figure_3_6_triggers() -> list[dict[str, Any]]:
    """The triggers of figure 3.6 (register the first patrol separately)."""
    return [
        {
            "label": "greet",
            "event_type": "PersonDetected",
            "mode": "permanent",
            "skip_while_active": True,
            "transaction": {
                "priority": GREET_PRIORITY,
                "label": "greet",
                "task_lists": [{"tasks": [_task("LoomoTalk", text="Hello! Nice to see you.")]}],
            },
        },
        {
            "label": "patrol-repeat",
            "event_type": "transaction.*",
            "filter": {"transaction.label": PATROL_LABEL, "transaction.state": ["finished", "aborted"]},
            "mode": "permanent",
            "transaction": patrol_transaction(),
        },
        {
            "label": "fall",
            "event_type": "PersonFall",
            "mode": "permanent",
            "transaction": {
                "priority": FALL_PRIORITY,
                "label": "fall",
                "task_lists": [
                    {
                        "tasks": [
                            _task("LoomoDrive", x_cm="$event.x_cm", y_cm="$event.y_cm", frame="global"),
                            _task("LoomoTalk", text="I saw you fall. Are you okay?"),
                            _task("LoomoWaitForUserResponse", expected="yes", timeout=10),
                        ]
                    }
                ],
            },
        },
        {
            "label": "help",
            "event_type": "LoomoBadUserResponseReceived",
            "mode": "permanent",
            "transaction": {
                "priority": FALL_PRIORITY,
                "label": "help",
                "task_lists": [{"tasks": [_task("LoomoCallForHelp", text="Calling for help now.")]}],
            },
        },
    ]
