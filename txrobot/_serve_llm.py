"""``txrobot serve llm``: language model workers, and the leader's LLM service that generates on them.

A worker loads the backend the ``--llm*`` options name (as ``txrobot up`` does), serves its
generation on the bus in the queue group ``llm`` (:class:`~txrobot.services.remote.BackendServer`)
and warms it; each generation call goes to one of however many workers run, so adding one adds
throughput. It keeps no state: the requests, their choices and the chat sessions are the leading
scheduler's (:func:`add_language`), kept in the shared store, so they survive a fail-over (one
generating then comes back failed, as after a restart).

The worker warms on the default map's locations and the default prompt (it does not know the
scheduler's): a prompt that differs (other locations, few-shot examples) shares the prefix up to
where it differs.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
from collections.abc import Awaitable, Callable

from txrobot._llm_setup import backend_of, chat_prompt, llm_config, warm_model
from txrobot.llm import Environment
from txrobot.llm.choices import ChoiceSettings
from txrobot.services.parameters import DEFAULT_LOCATIONS
from txrobot.services.remote import LLM_GROUP, LONG_TIMEOUT, BackendServer, RemoteBackend
from txrobot.shared.bus import Bus
from txrobot.system import ControlPlane

__all__ = ["add_language", "serve_llm"]

_COMMAND = "txrobot serve"


async def serve_llm(args: argparse.Namespace, bus_url: str, open_bus: Callable[[str], Awaitable[Bus]]) -> int:
    """Serve the backend of ``args`` on the bus ``open_bus(bus_url)`` until cancelled."""
    backend = backend_of(args, command=_COMMAND)
    if backend is None:
        raise SystemExit(f"{_COMMAND} llm: --llm none leaves a language model worker nothing to serve")
    settings = ChoiceSettings(prompt=chat_prompt(args, command=_COMMAND))  # the prompt the leader sends
    name = f"llm.{socket.gethostname()}-{os.getpid()}"
    try:
        bus = await open_bus(bus_url)
        try:
            async with BackendServer(bus, backend):
                flush = getattr(bus, "flush", None)
                if flush is not None:  # NATS: the server has the subscription before we say so
                    await flush()
                print(
                    f"{_COMMAND}: language model worker {name} serving {type(backend).__name__} "
                    f"(queue group {LLM_GROUP!r})",
                    flush=True,
                )
                environment = Environment.of(DEFAULT_LOCATIONS)
                await warm_model(backend, environment, settings, command=_COMMAND)
                await asyncio.Event().wait()  # until cancelled
        finally:
            await bus.close()
    finally:
        await backend.aclose()
    return 0


def add_language(args: argparse.Namespace, plane: ControlPlane) -> None:
    """The leader's LLM and chat services, generating on the workers (none with ``--llm none``).

    Call it before ``plane.start()``, which restores the stored requests and chat sessions. A
    chosen plan is evaluated on the leader's own twin (none with ``--no-twin``), as in ``txrobot up``.
    """
    if args.llm == "none":
        return
    backend = RemoteBackend(plane.bus, timeout=args.rpc_timeout, generation_timeout=LONG_TIMEOUT)
    prompt = chat_prompt(args, command=_COMMAND)
    plane.add_llm(backend, llm_config(getattr(args, "fewshot", None), prompt=prompt, command=_COMMAND))
