"""How an OpenAI-compatible server is asked for schema-constrained output: its *dialect*.

Servers agree on ``/chat/completions`` but not on how a JSON schema is passed:

* ``json_schema``: ``response_format: {type: json_schema, json_schema: {schema}}`` (OpenAI,
  llama.cpp's server, vLLM, Ollama >= 0.5);
* ``json_object_schema``: ``response_format: {type: json_object, schema}`` (llama-cpp-python's server);
* ``guided_json``: the extra body field ``guided_json: schema`` (vLLM);
* ``ollama_format``: the extra body field ``format: schema`` (Ollama);
* ``none``: no constraint; the parser alone validates the answer (any server).

``auto`` tries :data:`AUTO_ORDER` in turn on the first constrained request and keeps
the first that the server accepts. Only dialects that put the schema in
``response_format`` are tried: a server that does not know ``guided_json`` or
``format`` ignores the field silently, so accepting them proves nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..exceptions import BackendError

__all__ = ["AUTO", "AUTO_ORDER", "DIALECTS", "Dialect", "check_dialect", "refuses_format"]

#: The dialect name meaning "detect on the first constrained request".
AUTO = "auto"

Body = dict[str, Any]


@dataclass(frozen=True)
class Dialect:
    """One way of putting a JSON schema into a chat-completions request."""

    name: str
    constrained: bool
    """Whether the server constrains decoding to the schema (False: the parser validates only)."""
    _apply: Callable[[Body, dict[str, Any]], Body]

    def apply(self, body: Body, schema: dict[str, Any]) -> Body:
        """A copy of ``body`` asking for answers under ``schema``."""
        return self._apply(dict(body), schema)


def _json_schema(body: Body, schema: dict[str, Any]) -> Body:
    body["response_format"] = {
        "type": "json_schema",
        "json_schema": {"name": "response", "schema": schema, "strict": True},
    }
    return body


def _json_object_schema(body: Body, schema: dict[str, Any]) -> Body:
    body["response_format"] = {"type": "json_object", "schema": schema}
    return body


def _extra_field(name: str) -> Callable[[Body, dict[str, Any]], Body]:
    def apply(body: Body, schema: dict[str, Any]) -> Body:
        body[name] = schema
        return body

    return apply


def _unconstrained(body: Body, schema: dict[str, Any]) -> Body:
    return body


#: Every dialect by name.
DIALECTS: dict[str, Dialect] = {
    d.name: d
    for d in (
        Dialect("json_schema", True, _json_schema),
        Dialect("json_object_schema", True, _json_object_schema),
        Dialect("guided_json", True, _extra_field("guided_json")),
        Dialect("ollama_format", True, _extra_field("format")),
        Dialect("none", False, _unconstrained),
    )
}

#: What ``auto`` tries, in order; ``none`` is the last resort.
AUTO_ORDER = ("json_schema", "json_object_schema", "none")


def check_dialect(name: str) -> str:
    """``name`` if it is ``auto`` or a known dialect, else a ValueError naming the known ones."""
    if name != AUTO and name not in DIALECTS:
        raise ValueError(f"unknown dialect {name!r} (known: {', '.join((AUTO, *DIALECTS))})")
    return name


def refuses_format(error: BackendError) -> bool:
    """Whether a failed request was refused for its ``response_format`` (not for anything else).

    Servers answer a shape they do not take with 400 or 422 (OpenAI, vLLM) or even 500
    (llama-cpp-python's validation error), and name the field in the message.
    """
    status = getattr(error, "status", None)
    return status is not None and 400 <= status < 600 and "response_format" in error.message
