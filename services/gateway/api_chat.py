"""The chatbot over HTTP: one figure-4.2 chat session per user (thesis §4.2)."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from pydantic import BaseModel, ConfigDict, Field

from txrobot.services.chat import ChatSessionView, ChatState
from txrobot.services.exceptions import Unavailable
from txrobot.services.remote import ChatApi

from ._deps import plane_of, rate_key
from ._errors import ERROR_RESPONSES

__all__ = ["ChatInput", "ChatPick", "router"]

router = APIRouter(tags=["chat"], responses=ERROR_RESPONSES)


class ChatInput(BaseModel):
    """A line typed by the user: an instruction, a choice number, or ``q``."""

    model_config = ConfigDict(
        extra="forbid", json_schema_extra={"examples": [{"text": "drive to the kitchen"}]}
    )

    text: str = Field(min_length=1, max_length=2000, description="What the user typed.")


class ChatPick(BaseModel):
    """A clicked choice."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"choice": 1}]})

    choice: int = Field(ge=1, le=100, description="The choice's number as shown (1-based).")


def chat_of(request: Request) -> ChatApi:
    """The chat service, or 503 if the gateway runs without a language model."""
    service = plane_of(request).chat
    if service is None:
        raise Unavailable("this gateway runs without a language model, so without the chat")
    return service


@router.post("/chat/sessions", response_model=ChatSessionView, status_code=201)
async def create_session(request: Request) -> ChatSessionView:
    """Open a chat session (state ``start``, greeted); its id is the key to it."""
    return await chat_of(request).open()  # acknowledged only once committed


@router.get("/chat/sessions/{session_id}", response_model=ChatSessionView)
async def get_session(request: Request, session_id: str) -> ChatSessionView:
    """A session's state, choices and transcript."""
    return await chat_of(request).read(session_id)


@router.post("/chat/sessions/{session_id}/messages", response_model=ChatSessionView)
async def send_message(request: Request, session_id: str, body: ChatInput) -> ChatSessionView:
    """Handle a typed line as figure 4.2 says; answers once the bot has replied (choices, verdict...)."""
    chat = chat_of(request)
    if (await chat.read(session_id)).state is ChatState.START:
        _take_rate(request)  # an instruction costs a generation, like POST /llm/requests
    return await chat.say(session_id, body.text)


@router.post("/chat/sessions/{session_id}/pick", response_model=ChatSessionView)
async def pick_choice(request: Request, session_id: str, body: ChatPick) -> ChatSessionView:
    """Pick a choice by its number, like typing it."""
    return await chat_of(request).choose(session_id, body.choice)


@router.delete("/chat/sessions/{session_id}", status_code=204, response_class=Response)
async def close_session(request: Request, session_id: str) -> Response:
    """Forget a session."""
    await chat_of(request).end(session_id)  # once committed
    return Response(status_code=204)


def _take_rate(request: Request) -> None:
    limit = getattr(request.app.state, "llm_rate", None)
    if limit is not None:
        limit.take(rate_key(request))
