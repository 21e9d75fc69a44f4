"""Any OpenAI-compatible chat server (vLLM, Ollama, llama.cpp server, OpenAI) over httpx.

Structured output uses ``response_format: {"type": "json_schema", ...}``, which
these servers turn into guided decoding.
"""

from __future__ import annotations

from typing import Any

import httpx

from ..exceptions import BackendError
from .base import Backend, Message

__all__ = ["OpenAICompatibleBackend"]


class OpenAICompatibleBackend(Backend):
    """POSTs ``/chat/completions`` to ``base_url`` (e.g. ``http://127.0.0.1:8000/v1``)."""

    def __init__(
        self,
        base_url: str,
        model: str,
        *,
        api_key: str | None = None,
        timeout: float = 60.0,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        if not base_url.startswith(("http://", "https://")):
            raise ValueError(f"base_url must be an http(s) URL, got {base_url!r}")
        if not model:
            raise ValueError("a model name is required")
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.model = model
        self._client = httpx.AsyncClient(
            base_url=base_url.rstrip("/"), headers=headers, timeout=timeout, transport=transport
        )

    async def complete(
        self,
        messages: list[Message],
        *,
        temperature: float = 0.0,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> str:
        if not messages:
            raise ValueError("at least one message is required")
        body: dict[str, Any] = {
            "model": self.model,
            "messages": [{"role": m.role, "content": m.content} for m in messages],
            "temperature": temperature,
            "max_tokens": max_tokens,
        }
        if schema is not None:
            body["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": "response", "schema": schema, "strict": True},
            }
        return _answer(await self._post(body))

    async def _post(self, body: dict[str, Any]) -> Any:
        try:
            response = await self._client.post("/chat/completions", json=body)
        except httpx.TimeoutException as exc:
            raise BackendError(f"the server did not answer in time: {exc!r}", kind="timeout") from exc
        except httpx.HTTPError as exc:
            raise BackendError(f"the server is unreachable: {exc!r}", kind="connection") from exc
        if response.status_code != 200:
            raise BackendError(
                f"the server answered {response.status_code}: {response.text[:200]}",
                kind="status",
                status=response.status_code,
            )
        try:
            return response.json()
        except ValueError as exc:
            raise BackendError(
                f"the server's answer is not JSON: {response.text[:200]!r}", kind="body"
            ) from exc

    async def aclose(self) -> None:
        await self._client.aclose()


def _answer(data: Any) -> str:
    try:
        content = data["choices"][0]["message"]["content"]
    except (KeyError, IndexError, TypeError) as exc:
        raise BackendError(
            f"the server's answer has no choices[0].message.content: {data!r:.200}", kind="body"
        ) from exc
    if not isinstance(content, str):
        raise BackendError("the server's answer content is not text", kind="body")
    return content
