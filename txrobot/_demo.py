"""The scripted figure 3.6 run behind ``txrobot demo``."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from txrobot.examples import figure_3_6_triggers, patrol_transaction
from txrobot.shared.models import Event
from txrobot.system import ControlPlane
from txrobot.twin import FakeLoomo

__all__ = ["describe", "run_figure_3_6"]

_SHOWN = (
    "transaction.",
    "trigger.fired",
    "trigger.failed",
    "PersonDetected",
    "PersonFall",
    "LoomoBad",
    "task.failed",
)


def describe(event: Event) -> str | None:
    """One readable line for an event worth showing, else None."""
    if not event.type.startswith(_SHOWN):
        return None
    tx = event.payload.get("transaction")
    if isinstance(tx, dict):
        reason = f" ({tx['reason']})" if tx.get("reason") else ""
        return f"{event.type:<24} {tx['id']:<8} {tx.get('label', ''):<8} p={tx['priority']}{reason}"
    if event.type.startswith("trigger."):
        label = event.payload["trigger"].get("label", "")
        return f"{event.type:<24} {label} -> {event.payload.get('transaction', '')}"
    return f"{event.type:<24} {event.payload}"


async def run_figure_3_6(time_scale: float = 0.02, out: Callable[[str], None] = print) -> bool:
    """Run figure 3.6 on one simulated Loomo; True if every step happened."""
    async with ControlPlane() as plane:
        events = plane.bus.subscribe("**", maxsize=100_000)
        loomo = FakeLoomo(
            "loomo-1", x_cm=500, y_cm=500, locations=lambda: plane.world.locations, time_scale=time_scale
        )
        link = await plane.add_robot(loomo)
        for trigger in figure_3_6_triggers():
            await plane.triggers.register(trigger)
        await plane.transactions.register(patrol_transaction())
        await asyncio.sleep(4 * time_scale)
        await link.publish("PersonDetected", {"person": "visitor"})
        await asyncio.sleep(15 * time_scale)
        await plane.bus.publish("PersonFall", {"x_cm": 700.0, "y_cm": 300.0}, source="fall-camera")
        await asyncio.sleep(30 * time_scale)
        seen = []
        while (event := events.get_nowait()) is not None:
            seen.append(event)
            line = describe(event)
            if line:
                out(f"{event.timestamp:10.3f}  {line}")
    said = loomo.said
    ok = (
        "Hello! Nice to see you." in said
        and "Calling for help now." in said
        and any(
            e.type == "transaction.aborted" and "taken over" in e.payload["transaction"]["reason"]
            for e in seen
        )
        and sum(
            1
            for e in seen
            if e.type == "transaction.running" and e.payload["transaction"]["label"] == "patrol"
        )
        >= 2
    )
    out(f"spoken: {said}")
    out("figure 3.6: all steps happened" if ok else "figure 3.6: some steps are missing")
    return ok
