"""OpenAPI links: how one operation's answer names what later operations act on.

One table (``LINKS``) says, for an answer, which operation its values feed and how (a runtime
expression per parameter: ``$response.body#/id``, ``$request.path.name``). :func:`install_links`
writes them into the app's published schema, resolving each target's ``operationId`` from its method
and path, so a renamed route fails at start-up instead of publishing a dangling link. Clients and
schemathesis' stateful tests follow them (tests/test_gateway_stateful.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fastapi import FastAPI

__all__ = ["LINKS", "Link", "add_links", "install_links"]


@dataclass(frozen=True)
class Link:
    """An answer of ``source`` (``"METHOD /path"``) with ``status`` feeds ``target``'s ``parameters``."""

    name: str
    source: str
    status: str
    target: str
    parameters: dict[str, str] = field(default_factory=dict)
    request_body: Any = None
    description: str = ""


#: The operations links lead to, by the link's name.
_TARGETS = {
    "GetTransaction": "GET /transactions/{transaction_id}",
    "RemoveTransaction": "DELETE /transactions/{transaction_id}",
    "AbortTransaction": "POST /transactions/{transaction_id}/abort",
    "GetTrigger": "GET /triggers/{trigger_id}",
    "RemoveTrigger": "DELETE /triggers/{trigger_id}",
    "GetSession": "GET /chat/sessions/{session_id}",
    "SendMessage": "POST /chat/sessions/{session_id}/messages",
    "PickChoice": "POST /chat/sessions/{session_id}/pick",
    "CloseSession": "DELETE /chat/sessions/{session_id}",
    "GetRequest": "GET /llm/requests/{request_id}",
    "Choose": "POST /llm/requests/{request_id}/choose",
    "GetParameter": "GET /parameters/{name}",
    "RevokeToken": "DELETE /admin/tokens/{token_id}",
    "ConfigureCredential": "PUT /admin/robots/{robot}/credentials",
    "RevokeCredential": "DELETE /admin/robots/{robot}/credentials",
    "RobotResources": "GET /resources",
    "GetResource": "GET /resources/{resource_id}",
}
_TRANSACTION = (
    {"transaction_id": "$response.body#/id"},
    ("GetTransaction", "RemoveTransaction", "AbortTransaction"),
)
_SESSION = ({"session_id": "$response.body#/id"}, ("GetSession", "SendMessage", "PickChoice", "CloseSession"))
_REQUEST = ({"request_id": "$response.body#/id"}, ("GetRequest", "Choose"))
_CREDENTIAL = ({"robot": "$response.body#/robot"}, ("ConfigureCredential", "RevokeCredential"))

#: (source, status, parameters, link names): every answer that names something, and where it leads.
_FLOWS: tuple[tuple[str, str, dict[str, str], tuple[str, ...]], ...] = (
    ("POST /transactions", "201", *_TRANSACTION),
    ("POST /estop", "201", *_TRANSACTION),
    ("GET /transactions/{transaction_id}", "200", *_TRANSACTION),
    ("POST /transactions/{transaction_id}/abort", "200", _TRANSACTION[0], ("GetTransaction",)),
    ("POST /triggers", "201", {"trigger_id": "$response.body#/id"}, ("GetTrigger", "RemoveTrigger")),
    ("GET /triggers/{trigger_id}", "200", {"trigger_id": "$response.body#/id"}, ("RemoveTrigger",)),
    ("POST /chat/sessions", "201", *_SESSION),
    ("POST /chat/sessions/{session_id}/messages", "200", *_SESSION),
    ("POST /chat/sessions/{session_id}/pick", "200", *_SESSION),
    ("POST /llm/requests", "201", *_REQUEST),
    ("POST /llm/requests", "202", *_REQUEST),
    ("GET /llm/requests/{request_id}", "200", _REQUEST[0], ("Choose",)),
    # what a choice registered (no transaction when the twin refused it), and its request
    ("POST /llm/requests/{request_id}/choose", "200", {"transaction_id": "$response.body#/transaction"},
     ("GetTransaction",)),
    ("POST /llm/requests/{request_id}/choose", "200", {"request_id": "$response.body#/request"},
     ("GetRequest",)),
    # a parameter just set reads back as set
    ("PUT /parameters/{name}", "200", {"name": "$request.path.name"}, ("GetParameter",)),
    ("POST /admin/tokens", "201", {"token_id": "$response.body#/id"}, ("RevokeToken",)),
    ("POST /admin/robots/{robot}/credentials", "201", *_CREDENTIAL),
    ("PUT /admin/robots/{robot}/credentials", "200", *_CREDENTIAL),
    ("GET /robots/{robot}", "200", {"robot": "$response.body#/id"}, ("RobotResources",)),
    ("GET /robots/{robot}", "200", {"resource_id": "$response.body#/resources/0/id"}, ("GetResource",)),
)  # fmt: skip

LINKS: tuple[Link, ...] = (
    *(
        Link(name, source, status, _TARGETS[name], parameters)
        for source, status, parameters, names in _FLOWS
        for name in names
    ),
    # a parameter read can be set to what it is (and must be accepted)
    Link(
        "SetParameterAsRead",
        "GET /parameters/{name}",
        "200",
        "PUT /parameters/{name}",
        {"name": "$request.path.name"},
        request_body={"value": "$response.body#/value"},
    ),
)


def _operation(schema: dict[str, Any], key: str) -> dict[str, Any]:
    method, _, path = key.partition(" ")
    try:
        return schema["paths"][path][method.lower()]
    except KeyError:
        raise ValueError(f"an OpenAPI link names {key!r}, which the schema does not have") from None


def add_links(schema: dict[str, Any], links: tuple[Link, ...] = LINKS) -> dict[str, Any]:
    """Write ``links`` into ``schema``'s responses (in place) and return it."""
    for link in links:
        target = _operation(schema, link.target)
        responses = _operation(schema, link.source)["responses"]
        if link.status not in responses:
            raise ValueError(
                f"an OpenAPI link starts at {link.source!r} {link.status}, which is not documented"
            )
        entry: dict[str, Any] = {"operationId": target["operationId"]}
        if link.parameters:
            entry["parameters"] = dict(link.parameters)
        if link.request_body is not None:
            entry["requestBody"] = link.request_body
        if link.description:
            entry["description"] = link.description
        published = responses[link.status].setdefault("links", {})
        if link.name in published:
            raise ValueError(f"two OpenAPI links from {link.source!r} {link.status} are named {link.name!r}")
        published[link.name] = entry
    return schema


def install_links(app: FastAPI) -> None:
    """Make ``app.openapi()`` publish its schema with :data:`LINKS` (built once, like FastAPI's own)."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = add_links(build())
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
