"""The chatbot of thesis §4.2: one figure-4.2 state machine per chat session, over the LLM service.

With a store, each session (state, offered choices, transcript) is kept in the
``chat_sessions`` collection as it changes; :meth:`ChatService.send` returns
only once the change is committed, and :meth:`ChatService.start` brings the
sessions back (each with a fresh idle timeout). A session a restart caught
generating or evaluating comes back in ``start``, saying so.

Greedy first: a message gets its answer as soon as the LLM request offers a
choice (the greedy one); the sampled ones join the session's offer (and the
transcript's choices message) as they arrive, whenever the session is read.
Picking before they arrive drops them (the LLM service's rule).
"""

from __future__ import annotations

import asyncio
import logging
import secrets
from collections import OrderedDict

from txrobot.services.durable import Durable
from txrobot.services.exceptions import ServiceError
from txrobot.services.llm import LLMService, RequestRecord, RequestState, UnknownRequest
from txrobot.shared.clock import Clock, MonotonicClock
from txrobot.shared.store import Store

from .config import ChatConfig
from .exceptions import EmptyMessage, InvalidChatTransition, TooManySessions, UnknownSession
from .inputs import Pick, Quit, parse_choice_input
from .messages import MessageKind
from .replies import (
    GREETING,
    QUIT_REPLY,
    choose_prompt,
    execution_text,
    no_choices_text,
    retry_note,
    wrong_input_text,
)
from .session import ChatSession, ChatSessionView
from .states import ChatState

__all__ = ["COLLECTION", "ChatService"]

COLLECTION = "chat_sessions"
_RESTARTED = "The gateway restarted before this was answered; send your request again."

log = logging.getLogger(__name__)


class ChatService:
    """Chat sessions keyed by id, each with its own state; all share the one LLM service."""

    def __init__(
        self,
        llm: LLMService,
        config: ChatConfig | None = None,
        *,
        clock: Clock | None = None,
        store: Store | None = None,
    ) -> None:
        """``store``: where the sessions are kept; :meth:`start` restores them."""
        self.llm = llm
        self.config = config or ChatConfig()
        self._clock = clock or MonotonicClock()
        self._sessions: OrderedDict[str, ChatSession] = OrderedDict()
        self._durable = Durable(store, COLLECTION)
        self._restored = False
        self._restoring = asyncio.Lock()

    async def start(self) -> None:
        """Bring back the stored sessions (idempotent; :meth:`send` does it too if nobody did)."""
        async with self._restoring:
            if self._restored:
                return
            self._restored = True
            if self._durable.kept:
                await self.llm.start()  # the requests first: a restored chat may point at one
                await self._restore()

    async def commit(self) -> None:
        """Return once every change to the sessions so far is committed (before acknowledging it)."""
        await self._durable.commit()

    def create(self) -> ChatSession:
        """A new session in ``start``, greeted."""
        self._expire()
        if len(self._sessions) >= self.config.max_sessions:
            raise TooManySessions(
                f"{len(self._sessions)} chat sessions are open; try again later",
                limit=self.config.max_sessions,
            )
        session = ChatSession(secrets.token_urlsafe(16), self._clock.now(), self.config.max_transcript)
        session.say("bot", GREETING)
        self._sessions[session.id] = session
        self._save(session)
        return session

    def get(self, session_id: str) -> ChatSession:
        """The live session ``session_id`` (touching it keeps it alive)."""
        self._expire()
        session = self._sessions.get(session_id)
        if session is None:
            raise UnknownSession(f"no chat session {session_id!r}", session=session_id)
        session.last_active = self._clock.now()
        self._sessions.move_to_end(session_id)
        self._follow(session)
        return session

    def close(self, session_id: str) -> None:
        """Forget a session."""
        self.get(session_id)
        del self._sessions[session_id]
        self._durable.drop(session_id)

    def __len__(self) -> int:
        return len(self._sessions)

    async def send(self, session_id: str, text: str) -> ChatSession:
        """Handle one line from the user, as figure 4.2 says for the session's state."""
        await self.start()
        session = self.get(session_id)
        text = self._check(text)
        if session.state not in (ChatState.START, ChatState.CHOOSING):
            raise InvalidChatTransition(
                f"send: chat {session.id} is {session.state.value}; wait for the answer",
                session=session.id,
                state=session.state.value,
                call="send",
            )
        try:
            if session.state is ChatState.START:
                await self._instruct(session, text)
            else:
                await self._answer_choice(session, text)
        finally:
            self._save(session)  # whatever became of it (answered, refused, cut off)
            await self._durable.commit()  # acknowledged only once committed
        return session

    async def pick(self, session_id: str, number: int) -> ChatSession:
        """Pick choice ``number`` (1-based), like typing it."""
        return await self.send(session_id, str(number))

    # -- awaitable views (what the gateway awaits, here or over the bus) -----

    async def open(self) -> ChatSessionView:
        """A new session (:meth:`create`), returned once it is committed."""
        session = self.create()
        await self.commit()
        return session.view()

    async def read(self, session_id: str) -> ChatSessionView:
        """The session ``session_id`` as the API shows it (:meth:`get`, awaitable)."""
        await self.start()
        return self.get(session_id).view()

    async def say(self, session_id: str, text: str) -> ChatSessionView:
        """:meth:`send`, as the API shows the session afterwards."""
        return (await self.send(session_id, text)).view()

    async def choose(self, session_id: str, number: int) -> ChatSessionView:
        """:meth:`pick`, as the API shows the session afterwards."""
        return (await self.pick(session_id, number)).view()

    async def end(self, session_id: str) -> None:
        """Forget a session (:meth:`close`), returning once that is committed."""
        await self.start()
        self.close(session_id)
        await self.commit()

    # -- figure 4.2 ----------------------------------------------------------

    async def _instruct(self, session: ChatSession, text: str) -> None:
        record = await self.llm.submit(text)  # raises (Busy, ...) before anything changed
        session.move(ChatState.GENERATING, "send")
        session.say("user", text, request=record.id)
        self._save(session)  # a restart while generating finds the line and says it was cut off
        try:
            record = await self.llm.wait(record.id, timeout=self.config.generation_timeout_s, first=True)
        except BaseException:  # cancelled (client gone, shutdown): never leave the chat stuck generating
            session.reset("send")
            raise
        if record.state is RequestState.READY or record.offering:  # the greedy choice may come alone
            session.offer(record.id, record.choices)
            self._offer_choices(session, record)
            return
        session.reset("send")
        session.say("bot", self._nothing_to_choose(record), MessageKind.ERROR, request=record.id)

    async def _answer_choice(self, session: ChatSession, text: str) -> None:
        session.say("user", text, request=session.request)
        parsed = parse_choice_input(text, len(session.choices))
        if isinstance(parsed, Quit):
            session.reset("send")
            session.say("bot", QUIT_REPLY)
        elif isinstance(parsed, Pick):
            await self._choose(session, parsed.number)
        else:
            session.say(
                "bot",
                wrong_input_text(parsed.text, len(session.choices)),
                MessageKind.ERROR,
                request=session.request,
            )

    async def _choose(self, session: ChatSession, number: int) -> None:
        request = session.request
        assert request is not None  # choosing always has a request
        session.move(ChatState.EVALUATING, "send")
        self._save(session)
        try:
            execution = await self.llm.choose(request, session.choices[number - 1].index)
        except ServiceError as exc:
            session.move(ChatState.CHOOSING, "send")
            session.say(
                "bot", f"Choice {number} could not run: {exc.message}", MessageKind.ERROR, request=request
            )
            return
        except BaseException:  # as above: the LLM request is back to ready, so the chat is back to choosing
            session.move(ChatState.CHOOSING, "send")
            raise
        if execution.executed:
            session.reset("send")
        else:
            session.move(ChatState.CHOOSING, "send")
        session.say(
            "bot",
            execution_text(number, execution),
            MessageKind.VERDICT,
            request=request,
            execution=execution,
        )
        record = self.llm.get(request)
        renewed = record.state is RequestState.READY and record.choices != session.choices
        if not execution.executed and renewed:
            session.choices = list(record.choices)  # the twin rejected them all: the correction's choices
            self._offer_choices(session, record)

    # -- helpers -------------------------------------------------------------

    def _offer_choices(self, session: ChatSession, record: RequestRecord) -> None:
        session.say(
            "bot",
            choose_prompt(len(record.choices), more=record.offering),
            MessageKind.CHOICES,
            request=record.id,
            choices=list(record.choices),
            note=retry_note(record),
        )

    def _follow(self, session: ChatSession) -> None:
        """Let the choices that joined the request since it was offered join the session's offer."""
        if session.state is not ChatState.CHOOSING or session.request is None:
            return
        try:
            record = self.llm.get(session.request)
        except UnknownRequest:
            return
        offered = [choice.response for choice in session.choices]
        if [choice.response for choice in record.choices[: len(offered)]] != offered:
            return  # another offer (a correction turn's): _choose shows it
        message = session.last(MessageKind.CHOICES, record.id)
        text = choose_prompt(len(record.choices), more=record.offering)
        if len(record.choices) == len(offered) and (message is None or message.text == text):
            return
        session.choices = list(record.choices)
        if message is not None:  # the page shows the one list growing
            message.choices, message.text = list(record.choices), text
        self._save(session)

    def _nothing_to_choose(self, record: RequestRecord) -> str:
        if record.state is RequestState.GENERATING:
            seconds = self.config.generation_timeout_s
            return f"The language model did not answer within {seconds:g} s. Try again."
        return no_choices_text(record)

    def _save(self, session: ChatSession) -> None:
        if session.id in self._sessions:  # a closed or expired session stays gone
            self._durable.save(session.id, session.doc())

    async def _restore(self) -> None:
        """Bring back the kept sessions; one a restart cut off mid-answer is back in ``start``."""
        now = self._clock.now()
        for key, doc in (await self._durable.load()).items():
            if key in self._sessions:
                continue
            try:
                session = ChatSession.from_doc(doc, now, self.config.max_transcript)
            except (ValueError, KeyError, TypeError) as exc:
                log.warning("stored chat session is not readable and was dropped: %s", exc)
                self._durable.drop(key)
                continue
            self._sessions[key] = session
            if session.state in (ChatState.GENERATING, ChatState.EVALUATING):
                session.interrupt(_RESTARTED)
                self._save(session)
        await self._durable.commit()

    def _check(self, text: object) -> str:
        if not isinstance(text, str) or not text.strip():
            raise EmptyMessage("the message is empty", field="text")
        if len(text) > self.config.max_text_chars:
            limit = self.config.max_text_chars
            raise EmptyMessage(f"the message is longer than {limit} characters", field="text", limit=limit)
        return text.strip()

    def _expire(self) -> None:
        deadline = self._clock.now() - self.config.idle_timeout_s
        # Ordered by last use: the stale ones are at the front.
        while self._sessions:
            oldest = next(iter(self._sessions.values()))
            if oldest.last_active > deadline:
                break
            del self._sessions[oldest.id]
            self._durable.drop(oldest.id)
