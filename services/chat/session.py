"""One chat session: its state in figure 4.2, the offered choices and the transcript."""

from __future__ import annotations

from collections import deque
from typing import Any

from pydantic import BaseModel

from txrobot.llm.choices import Choice

from .exceptions import InvalidChatTransition
from .messages import ChatMessage, MessageKind
from .states import ALLOWED, ChatState

__all__ = ["ChatSession", "ChatSessionView"]


class ChatSessionView(BaseModel):
    """A session as the API shows it."""

    id: str
    """Session id (keep it private: it is the key to this chat)."""
    state: ChatState
    """Where the chat is in figure 4.2."""
    request: str | None
    """The LLM request whose choices are offered (while choosing)."""
    choices: list[Choice]
    """The choices on offer (empty unless choosing)."""
    messages: list[ChatMessage]
    """The transcript, oldest first (bounded)."""


class ChatSession:
    """The server-side state of one user's chat."""

    def __init__(self, session_id: str, now: float, max_transcript: int) -> None:
        self.id = session_id
        self.state = ChatState.START
        self.request: str | None = None
        self.choices: list[Choice] = []
        self.last_active = now
        self._transcript: deque[ChatMessage] = deque(maxlen=max_transcript)
        self._seq = 0

    def move(self, target: ChatState, call: str) -> None:
        """Change state, or :class:`InvalidChatTransition` naming ``call``."""
        if target not in ALLOWED[self.state]:
            raise InvalidChatTransition(
                f"{call}: chat {self.id} is {self.state.value}, cannot become {target.value}",
                session=self.id,
                state=self.state.value,
                target=target.value,
                call=call,
            )
        self.state = target

    def offer(self, request: str, choices: list[Choice]) -> None:
        """Enter ``choosing`` with ``choices`` of ``request``."""
        self.move(ChatState.CHOOSING, "offer")
        self.request, self.choices = request, list(choices)

    def reset(self, call: str) -> None:
        """Back to ``start``, forgetting the offered choices."""
        self.move(ChatState.START, call)
        self.request, self.choices = None, []

    def say(self, role: str, text: str, kind: MessageKind = MessageKind.TEXT, **extra: Any) -> ChatMessage:
        """Append a message to the transcript."""
        self._seq += 1
        message = ChatMessage(seq=self._seq, role=role, kind=kind, text=text, **extra)
        self._transcript.append(message)
        return message

    def last(self, kind: MessageKind, request: str) -> ChatMessage | None:
        """The newest message of ``kind`` about ``request`` still in the transcript."""
        for message in reversed(self._transcript):
            if message.kind is kind and message.request == request:
                return message
        return None

    def doc(self) -> dict[str, Any]:
        """The session as the store keeps it (JSON); :meth:`from_doc` reads it back."""
        return {
            "id": self.id,
            "state": self.state.value,
            "request": self.request,
            "choices": [choice.model_dump(mode="json") for choice in self.choices],
            "seq": self._seq,
            "messages": [message.model_dump(mode="json") for message in self._transcript],
        }

    @classmethod
    def from_doc(cls, doc: dict[str, Any], now: float, max_transcript: int) -> ChatSession:
        """A session read back from the store (``now``: its idle time starts again)."""
        session = cls(str(doc["id"]), now, max_transcript)
        session.state = ChatState(doc["state"])
        session.request = doc.get("request")
        session.choices = [Choice.model_validate(choice) for choice in doc.get("choices", [])]
        session._transcript.extend(ChatMessage.model_validate(m) for m in doc.get("messages", []))
        session._seq = max([int(doc.get("seq", 0))] + [m.seq for m in session._transcript])
        return session

    def interrupt(self, text: str) -> None:
        """Back to ``start`` after a restart cut off the work in progress, saying so."""
        self.say("bot", text, MessageKind.ERROR, request=self.request)
        self.state, self.request, self.choices = ChatState.START, None, []

    def view(self) -> ChatSessionView:
        """A snapshot for the API."""
        return ChatSessionView(
            id=self.id,
            state=self.state,
            request=self.request,
            choices=self.choices,
            messages=list(self._transcript),
        )
