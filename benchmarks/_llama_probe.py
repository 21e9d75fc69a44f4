"""One round of ``bench_llm.py --builds``, in a process of its own (its ``llama_cpp`` build is the one
``PYTHONPATH`` finds first): time to the greedy choice from the main thread and from a worker
thread, and to three choices as the LLM service makes them (greedy alone, then two sampled; each
call in a fresh thread, as ``_offload.offload`` runs it).

    python benchmarks/_llama_probe.py '{"threads": 2, "reps": 1}'

Prints one JSON line: the seconds of every measurement, the greedy tokens, and llama.cpp's system
line (whether it was built with OpenMP).
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time

from txrobot.llm import Environment, system_prompt
from txrobot.llm.backends import GenerationRequest, LlamaCppBackend, LocalModelConfig, Message
from txrobot.llm.vocabulary import response_schema
from txrobot.services.parameters import DEFAULT_LOCATIONS

#: The typical requests of bench_llm.py whose greedy answer is ~40 tokens.
TEXTS = (
    "Go to the kitchen and say hello there.",
    "Ask the user whether they want a coffee and wait for the answer.",
)


def _ask(text: str, temperature: float = 0.0) -> GenerationRequest:
    system = Message("system", system_prompt("default", locations=sorted(DEFAULT_LOCATIONS)))
    return GenerationRequest((system, Message("user", text)), temperature)


def _in_thread(work):
    """``work()`` in a fresh thread (what ``offload`` does), joined."""
    box: list = []
    thread = threading.Thread(target=lambda: box.append(work()), name="txrobot-llm")
    thread.start()
    thread.join()
    return box[0]


def main() -> None:
    options = json.loads(sys.argv[1])
    if options.get("n_batch"):
        from txrobot.llm.backends import _llama

        _llama.LlamaEngine.__init__.__kwdefaults__["n_batch"] = options["n_batch"]
    import llama_cpp

    schema = response_schema(bounded=True, locations=Environment.of(DEFAULT_LOCATIONS).locations)
    backend = LlamaCppBackend(LocalModelConfig(threads=options.get("threads")))
    backend.prepare(list(_ask("hello").messages), schema)
    info = llama_cpp.llama_print_system_info().decode()
    results: dict[str, list[float]] = {"main": [], "worker": [], "three": []}
    tokens = {}

    def greedy(text: str):
        return backend.generate([_ask(text)], schema=schema, max_tokens=384)[0]

    def sampled(text: str):
        return backend.generate([_ask(text, 0.7), _ask(text, 0.7)], schema=schema, max_tokens=384)

    for text in TEXTS:  # the guide compiled, the caches touched: not timed
        backend.generate([_ask(text)], schema=schema, max_tokens=4)
    for _ in range(options.get("reps", 1)):
        for text in TEXTS:
            started = time.perf_counter()
            tokens[text] = greedy(text).tokens
            results["main"].append(time.perf_counter() - started)
            started = time.perf_counter()
            _in_thread(lambda text=text: greedy(text))
            results["worker"].append(time.perf_counter() - started)
            started = time.perf_counter()
            _in_thread(lambda text=text: greedy(text))
            _in_thread(lambda text=text: sampled(text))
            results["three"].append(time.perf_counter() - started)
    print(json.dumps({
        **results, "tokens": tokens, "openmp": "OPENMP = 1" in info, "pid": os.getpid(),
        "module": llama_cpp.__file__,
    }))  # fmt: skip


if __name__ == "__main__":
    main()
