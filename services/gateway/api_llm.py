"""Plain-language control: a user request → choices; a choice → the twin's verdict → execution."""

from __future__ import annotations

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from txrobot.llm import PROMPTS, ChoiceSettings, FewShotExample
from txrobot.llm.backends import Readiness
from txrobot.services.exceptions import InvalidArgument, Unavailable
from txrobot.services.llm import Execution, RequestRecord, RequestState
from txrobot.services.llm.status import LLMStatus
from txrobot.services.remote import LanguageApi

from ._deps import plane_of, rate_key
from ._errors import ERROR_RESPONSES, error_response

__all__ = ["ChooseRequest", "LLMStatus", "UserRequest", "router"]

router = APIRouter(tags=["language"], responses=ERROR_RESPONSES)

#: Seconds a client is asked to wait while the model warms (~2 s from llama.cpp's cache on disk).
RETRY_AFTER_WARMING = 2


class UserRequest(BaseModel):
    """What the user asks the robots to do, and optionally how to generate the choices."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"text": "go to the kitchen and say hello"}]},
    )

    text: str = Field(min_length=1, description="The request in plain language.")
    n: int | None = Field(None, ge=1, le=10, description="Answers to generate (default 3).")
    temperature: float | None = Field(None, gt=0, le=2, description="Temperature of answers after the first.")
    prompt: str | None = Field(None, description=f"System prompt variant: {', '.join(PROMPTS)}.")
    guided: bool | None = Field(None, description="Constrain generation to the JSON schema.")
    fewshot: str | None = Field(
        None,
        max_length=500,
        description="Few-shot examples for the prompt: a set of llm/fewshot/sets.json, pool ids "
        "(aom-0,tsl-1) or none (default: GET /llm's settings.fewshot). Files are not accepted here: "
        "a best-set.json of txrobot eval fewshot is given to txrobot up --fewshot.",
    )


class ChooseRequest(BaseModel):
    """The user's pick."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"choice": 0}]})

    choice: int = Field(ge=0, description="Index of the chosen answer.")


def llm_of(request: Request) -> LanguageApi:
    """The LLM service, or 503 if the gateway runs without one."""
    service = plane_of(request).llm
    if service is None:
        raise Unavailable("this gateway runs without a language model")
    return service


@router.post(
    "/llm/requests",
    response_model=RequestRecord,
    status_code=201,
    responses={202: {"model": RequestRecord, "description": "Accepted (wait=false): generating"}},
)
async def submit_request(
    request: Request,
    response: Response,
    body: UserRequest,
    wait: bool = Query(True, description="Answer once the choices are ready (else 202 at once)."),
) -> RequestRecord | JSONResponse:
    """Translate a request into choices (each step is also an ``llm.*`` event on /ws).

    While the model warms up (``GET /llm`` says ``warming``) this answers 503 with ``Retry-After``.
    """
    service = llm_of(request)
    if (await service.status()).state is Readiness.WARMING:
        return _warming()
    limit = getattr(request.app.state, "llm_rate", None)
    if limit is not None:
        limit.take(rate_key(request))
    settings = _settings(await service.defaults(), body) if _overrides(body) else None
    fewshot = None if settings is None else _set_name(body, settings)
    record = await service.submit(body.text, settings=settings, fewshot=fewshot)
    if not wait:
        response.status_code = 202
        return record
    return await service.wait(record.id)


@router.get("/llm/requests", response_model=list[RequestRecord])
async def list_requests(request: Request, limit: int = Query(100, ge=1, le=1000)) -> list[RequestRecord]:
    """User requests, newest first."""
    return await llm_of(request).records(limit)


@router.get("/llm/requests/{request_id}", response_model=RequestRecord)
async def get_request(
    request: Request, request_id: str, wait: float = Query(0, ge=0, le=120, description="Seconds to wait")
) -> RequestRecord:
    """One request with its choices; ``wait`` waits for them while it is generating."""
    service = llm_of(request)
    record = await service.record(request_id)
    if wait and record.state is RequestState.GENERATING:
        record = await service.wait(request_id, timeout=wait)
    return record


@router.post("/llm/requests/{request_id}/choose", response_model=Execution)
async def choose(request: Request, request_id: str, body: ChooseRequest) -> Execution:
    """Run the chosen answer on the twin; if it passes there, register it with the control plane."""
    return await llm_of(request).choose(request_id, body.choice)


@router.get("/llm", response_model=LLMStatus)
async def status(request: Request) -> LLMStatus:
    """Which backend answers and with what defaults."""
    return await llm_of(request).status()


def _warming() -> JSONResponse:
    """503 while the model warms: a request now would wait behind the warm-up (seconds, cold: minutes)."""
    response = error_response(
        503, "Warming", f"the language model is warming up; try again in {RETRY_AFTER_WARMING} s"
    )
    response.headers["Retry-After"] = str(RETRY_AFTER_WARMING)
    return response


def _overrides(body: UserRequest) -> bool:
    """Whether the request sets anything the service's defaults would otherwise decide."""
    return any(
        value is not None for value in (body.n, body.temperature, body.prompt, body.guided, body.fewshot)
    )


def _settings(base: ChoiceSettings, body: UserRequest) -> ChoiceSettings:
    if body.prompt is not None and body.prompt not in PROMPTS:
        known = ", ".join(PROMPTS)
        raise InvalidArgument(f"unknown prompt {body.prompt!r}; choose one of {known}", field="prompt")
    return ChoiceSettings(
        n=body.n or base.n,
        temperature=body.temperature or base.temperature,
        max_tokens=base.max_tokens,
        guided=base.guided if body.guided is None else body.guided,
        prompt=body.prompt or base.prompt,
        examples=base.examples if body.fewshot is None else _examples(body.fewshot),
        greedy_first=base.greedy_first,
    )


def _set_name(body: UserRequest, settings: ChoiceSettings) -> str | None:
    """What the record names: the request's set, "" for none, None for the configured set."""
    if body.fewshot is None:
        return None
    return body.fewshot.strip() if settings.examples else ""


def _examples(name: str) -> tuple[FewShotExample, ...]:
    """The examples of the few-shot set ``name`` (422 naming the known sets if there is none)."""
    from txrobot.llm.fewshot import FewShotError, examples_for, resolve_fewshot  # lazy: imports the runner

    if any(mark in name for mark in ("/", "\\")) or name.strip().lower().endswith(".json"):
        # a path would let a caller probe the gateway's file system; files are for the operator
        raise InvalidArgument(
            "a file is not accepted over the API: name a set or pool ids (txrobot up --fewshot takes files)",
            field="fewshot",
        )
    try:
        return examples_for(resolve_fewshot(name))
    except FewShotError as exc:
        raise InvalidArgument(exc.message, field="fewshot") from exc
