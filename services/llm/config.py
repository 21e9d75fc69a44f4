"""Settings of the LLM service."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from txrobot.llm.choices import ChoiceSettings

__all__ = ["LLMServiceConfig"]


@dataclass(frozen=True)
class LLMServiceConfig:
    """Limits and defaults of the LLM service."""

    choices: ChoiceSettings = field(default_factory=ChoiceSettings)
    """How many answers, at what temperature, with which prompt."""
    max_text_chars: int = 2000
    """Longest user request accepted."""
    max_pending: int = 8
    """Requests generating or waiting to generate at once; more are refused (429)."""
    history: int = 1000
    """User requests kept (the oldest are forgotten first)."""
    priority: int = 5
    """Priority of the transactions and triggers a chosen answer registers."""
    trigger_mode: str = "once"
    """Mode of the triggers a chosen answer registers (once, repeat, permanent)."""
    evaluate: bool = True
    """Run a chosen answer on the twin first, when an evaluator is present."""
    retries: int = 1
    """Self-correction: how many times (0..3) a request whose every answer failed is asked again, the
    model told why each failed (the parser's or an environment check's reason, the twin's failure).
    A generation with no usable answer retries at once; a twin rejection retries once every choice
    on offer was rejected. 0 turns it off."""
    retry_budget_s: float = 30.0
    """Time all correction turns of one request may take together (seconds, above 0); a turn still
    running then is cut off and the request keeps what it had."""
    fewshot: str = ""
    """The few-shot set of the chat's prompt by name (``txrobot up --fewshot``): a set of
    ``llm/fewshot/sets.json``, a ``best-set.json`` of ``txrobot eval fewshot`` or pool ids. Its
    examples replace ``choices.examples`` (empty: ``choices.examples`` as given); ``GET /llm``
    reports it and each request's record names the set it was generated with. An unknown name
    raises :class:`~txrobot.llm.fewshot.UnknownSet`."""

    def __post_init__(self) -> None:
        if self.max_text_chars < 1 or self.max_pending < 1 or self.history < 1:
            raise ValueError("max_text_chars, max_pending and history must be at least 1")
        if self.trigger_mode not in ("once", "repeat", "permanent"):
            raise ValueError(f"unknown trigger mode {self.trigger_mode!r}")
        if not 0 <= self.retries <= 3:
            raise ValueError(f"retries must be within 0..3, got {self.retries}")
        if not 0 < self.retry_budget_s <= 600:
            raise ValueError(f"retry_budget_s must be within (0, 600], got {self.retry_budget_s}")
        if self.fewshot.strip():
            # lazy: the few-shot package imports the evaluation runner
            from txrobot.llm.fewshot import examples_for, resolve_fewshot

            examples = examples_for(resolve_fewshot(self.fewshot))
            object.__setattr__(self, "choices", replace(self.choices, examples=examples))
            object.__setattr__(self, "fewshot", self.fewshot.strip() if examples else "")  # "none": none
