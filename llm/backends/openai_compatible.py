"""Any OpenAI-compatible chat server (OpenAI, vLLM, Ollama, llama.cpp, llama-cpp-python) over httpx.

Servers differ in how they take a JSON schema (``_dialects.py``): the backend uses the
configured dialect, or with ``dialect="auto"`` detects it on the first constrained
request and keeps it. ``n > 1`` identical requests go out as one request with the API's
``n`` where the server honours it, else as separate requests (llama-cpp-python's server,
for one, ignores ``n`` and answers one choice).

At most ``parallel`` requests are in flight at once (default 1); the others wait in the
backend, so ``timeout`` bounds the server's work on one request, not the time it queues
behind the others. A server that answers one request at a time (llama-cpp-python's, one
slot of llama.cpp's, Ollama's default) would otherwise hold a batch's last request for the
whole batch and time it out. Raise ``parallel`` for servers that batch (vLLM, OpenAI).
The default ``timeout`` (300 s) leaves room for a CPU server's first request, which
evaluates the whole ~2,400-token system prompt: ``txrobot integrate --quick`` against
llama-cpp-python's server on the embedded model timed out at the former 60 s on its first
request (2 busy cores, load ~6), and a larger model on a CPU takes minutes there.
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from typing import Any

import httpx

from ..exceptions import BackendError
from ._dialects import AUTO, AUTO_ORDER, DIALECTS, Dialect, check_dialect, refuses_format
from .base import Backend, GenerationRequest, Message

__all__ = ["OpenAICompatibleBackend"]

#: How much of a server's error message is kept in a BackendError.
_MESSAGE_CHARS = 400


class OpenAICompatibleBackend(Backend):
    """POSTs ``/chat/completions`` to ``base_url`` (e.g. ``http://127.0.0.1:8000/v1``).

    ``dialect``: how a schema is sent (``txrobot.llm.backends._dialects.DIALECTS``), or
    ``"auto"`` to detect it. ``timeout``: seconds for each HTTP request, from when it is sent.
    ``parallel``: requests in flight at once (1..64; the rest wait their turn untimed).
    """

    def __init__(
        self,
        base_url: str,
        model: str,
        *,
        api_key: str | None = None,
        timeout: float = 300.0,
        dialect: str = AUTO,
        parallel: int = 1,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        if not base_url.startswith(("http://", "https://")):
            raise ValueError(f"base_url must be an http(s) URL, got {base_url!r}")
        if not model:
            raise ValueError("a model name is required")
        if timeout <= 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        if not 1 <= parallel <= 64:
            raise ValueError(f"parallel must be within 1..64, got {parallel}")
        self.model = model
        self.configured_dialect = check_dialect(dialect)
        self._dialect: Dialect | None = None if dialect == AUTO else DIALECTS[dialect]
        self._refusals: dict[str, str] = {}
        self._detecting = asyncio.Lock()
        self._honours_n: bool | None = None
        self.parallel = parallel
        """Requests in flight at once."""
        self._slots = asyncio.Semaphore(parallel)  # requests in flight; the timeout starts on sending
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self._client = httpx.AsyncClient(
            base_url=base_url.rstrip("/"), headers=headers, timeout=timeout, transport=transport
        )

    @property
    def dialect(self) -> str | None:
        """The dialect in use; None while ``auto`` has not yet seen a constrained request."""
        return None if self._dialect is None else self._dialect.name

    @property
    def honours_n(self) -> bool | None:
        """Whether the server answers ``n`` choices to one request (None: not yet asked)."""
        return self._honours_n

    @property
    def structured_output(self) -> dict[str, Any]:
        """How schemas reach the server, for ``GET /llm``: dialect, constrained, note."""
        if self._dialect is None:
            return {
                "dialect": None,
                "configured": self.configured_dialect,
                "constrained": None,
                "note": "the dialect is detected on the first schema-constrained request",
            }
        note = None
        if not self._dialect.constrained:
            refused = "; ".join(f"{name}: {why}" for name, why in self._refusals.items())
            why = f"the server refused every schema dialect ({refused})" if refused else "dialect 'none'"
            note = f"{why}: answers are unconstrained and only the parser checks them"
        return {
            "dialect": self._dialect.name,
            "configured": self.configured_dialect,
            "constrained": self._dialect.constrained,
            "note": note,
        }

    async def complete(
        self,
        messages: list[Message],
        *,
        temperature: float = 0.0,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> str:
        return (await self._choices(messages, temperature, max_tokens, schema, 1))[0]

    async def complete_many(
        self,
        requests: Sequence[GenerationRequest],
        *,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> list[str]:
        """Identical requests (same chat and temperature) are one ``n`` request; groups run in parallel."""
        groups: dict[GenerationRequest, list[int]] = {}
        for index, request in enumerate(requests):
            groups.setdefault(request, []).append(index)
        answers: list[str] = [""] * len(requests)
        results = await asyncio.gather(
            *(
                self._many(list(r.messages), r.temperature, max_tokens, schema, len(i))
                for r, i in groups.items()
            )
        )
        for indices, texts in zip(groups.values(), results, strict=True):
            for index, text in zip(indices, texts, strict=True):
                answers[index] = text
        return answers

    async def _many(
        self, messages: list[Message], temperature: float, max_tokens: int, schema: dict | None, n: int
    ) -> list[str]:
        """``n`` answers: one request with ``n`` unless the server is known not to honour it."""
        if n == 1 or self._honours_n is False:
            return await self._parallel(messages, temperature, max_tokens, schema, n)
        try:
            texts = await self._choices(messages, temperature, max_tokens, schema, n)
        except BackendError as exc:
            if exc.kind != "status":
                raise
            # some servers (llama.cpp's) refuse n != 1; the single requests below tell whether that was it
            texts = await self._parallel(messages, temperature, max_tokens, schema, n)
            self._honours_n = False
            return texts
        self._honours_n = len(texts) >= n
        if len(texts) < n:
            texts += await self._parallel(messages, temperature, max_tokens, schema, n - len(texts))
        return texts[:n]

    async def _parallel(
        self, messages: list[Message], temperature: float, max_tokens: int, schema: dict | None, n: int
    ) -> list[str]:
        single = (self._choices(messages, temperature, max_tokens, schema, 1) for _ in range(n))
        return [texts[0] for texts in await asyncio.gather(*single)]

    async def _choices(
        self, messages: list[Message], temperature: float, max_tokens: int, schema: dict | None, n: int
    ) -> list[str]:
        """Every choice's text of one request (``n`` asked; the server may answer fewer)."""
        if not messages:
            raise ValueError("at least one message is required")
        body: dict[str, Any] = {
            "model": self.model,
            "messages": [{"role": m.role, "content": m.content} for m in messages],
            "temperature": temperature,
            "max_tokens": max_tokens,
        }
        if n > 1:
            body["n"] = n
        data = await self._post(body) if schema is None else await self._constrained(body, schema)
        return _texts(data)

    async def _constrained(self, body: dict[str, Any], schema: dict[str, Any]) -> Any:
        if self._dialect is None:
            async with self._detecting:  # concurrent first requests wait for one detection
                if self._dialect is None:
                    return await self._detect(body, schema)
        return await self._post_in(self._dialect, body, schema)

    async def _detect(self, body: dict[str, Any], schema: dict[str, Any]) -> Any:
        """Try :data:`AUTO_ORDER`; keep the first dialect the server accepts."""
        for name in AUTO_ORDER:
            dialect = DIALECTS[name]
            try:
                data = await self._post(dialect.apply(body, schema))
            except BackendError as exc:
                if dialect.constrained and refuses_format(exc):
                    self._refusals[name] = exc.server_message
                    continue
                raise
            self._dialect = dialect
            return data
        raise AssertionError("the last dialect of AUTO_ORDER sends no response_format")  # pragma: no cover

    async def _post_in(self, dialect: Dialect, body: dict[str, Any], schema: dict[str, Any]) -> Any:
        try:
            return await self._post(dialect.apply(body, schema))
        except BackendError as exc:
            if self.configured_dialect != AUTO and refuses_format(exc):
                raise BackendError(
                    f"the server refused the {dialect.name!r} dialect's request ({exc.server_message}); "
                    "choose another with --llm-dialect (TXROBOT_LLM_DIALECT), or 'auto' to detect it",
                    kind="status",
                    status=exc.status,
                    dialect=dialect.name,
                    server_message=exc.server_message,
                ) from exc
            raise

    async def _post(self, body: dict[str, Any]) -> Any:
        try:
            async with self._slots:
                response = await self._client.post("/chat/completions", json=body)
        except httpx.TimeoutException as exc:
            timeout = self._client.timeout.read
            raise BackendError(
                f"the server did not answer in time ({timeout} s): {exc!r}", kind="timeout", timeout=timeout
            ) from exc
        except httpx.HTTPError as exc:
            raise BackendError(f"the server is unreachable: {exc!r}", kind="connection") from exc
        if response.status_code != 200:
            message = _server_message(response)
            raise BackendError(
                f"the server answered {response.status_code}: {message}",
                kind="status",
                status=response.status_code,
                server_message=message,
            )
        try:
            return response.json()
        except ValueError as exc:
            raise BackendError(
                f"the server's answer is not JSON: {response.text[:200]!r}", kind="body"
            ) from exc

    async def aclose(self) -> None:
        await self._client.aclose()


def _server_message(response: httpx.Response) -> str:
    """The error text a server gives (OpenAI's ``error.message``, FastAPI's ``detail``, or the body), on
    one line."""
    return " ".join(_error_text(response).split())[:_MESSAGE_CHARS]


def _error_text(response: httpx.Response) -> str:
    try:
        data = response.json()
    except ValueError:
        return response.text
    if isinstance(data, dict):
        error = data.get("error")
        if isinstance(error, dict) and isinstance(error.get("message"), str):
            return error["message"]
        for value in (error, data.get("detail"), data.get("message")):
            if value:
                return value if isinstance(value, str) else repr(value)
    return response.text


def _texts(data: Any) -> list[str]:
    try:
        choices = data["choices"]
        texts = [choice["message"]["content"] for choice in choices]
    except (KeyError, IndexError, TypeError) as exc:
        raise BackendError(
            f"the server's answer has no choices[].message.content: {data!r:.200}", kind="body"
        ) from exc
    if not texts:
        raise BackendError(f"the server's answer has no choices: {data!r:.200}", kind="body")
    if not all(isinstance(text, str) for text in texts):
        raise BackendError("the server's answer content is not text", kind="body")
    return texts
