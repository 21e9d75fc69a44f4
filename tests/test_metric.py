"""The evaluation metric (thesis section 5.1.3): definitions, worked examples, decisions, brute force."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from txrobot.llm import (
    instruction_similarity,
    list_compatibility,
    list_similarity,
    response_similarity,
    score,
    sequence_similarity,
)
from txrobot.llm.vocabulary import (
    Coordinate,
    Direct,
    DirectBody,
    EventBased,
    EventBasedBody,
    GlobalCoordinateInCm,
    HeadRotation,
    LocalCoordinateInCm,
    LoomoDrivesTo,
    LoomoRotates,
    LoomoSetsHeadRotationPitchYaw,
    LoomoSpeaks,
    LoomoWaitsForUserResponse,
    NamedLocation,
    Response,
    TopicEvent,
)

STOP = "StartingEmergencyStop"


def rotate(degrees):
    return LoomoRotates(LoomoRotates=degrees)


def speak(text):
    return LoomoSpeaks(LoomoSpeaks=text)


def head(pitch, yaw):
    return LoomoSetsHeadRotationPitchYaw(LoomoSetsHeadRotationPitchYaw=HeadRotation(pitch=pitch, yaw=yaw))


def wait(answer):
    return LoomoWaitsForUserResponse(LoomoWaitsForUserResponse=answer)


def local(x, y):
    return LoomoDrivesTo(LoomoDrivesTo=LocalCoordinateInCm(LocalCoordinateInCm=Coordinate(x=x, y=y)))


def glob(x, y):
    return LoomoDrivesTo(LoomoDrivesTo=GlobalCoordinateInCm(GlobalCoordinateInCm=Coordinate(x=x, y=y)))


def named(name):
    return LoomoDrivesTo(LoomoDrivesTo=NamedLocation(NamedLocation=name))


def topic(name):
    return TopicEvent(Topic=name)


def entry(event, *instructions):
    """A Direct list for event None, else an EventBased one."""
    if event is None:
        return Direct(Direct=DirectBody(instructions=list(instructions)))
    return EventBased(EventBased=EventBasedBody(event=event, instructions=list(instructions)))


def direct(*instructions):
    return entry(None, *instructions)


def response(*entries):
    return Response(list(entries))


# --- brute-force references, in the thesis' own form ------------------------


def ascending_maps(m, n):
    """Every sigma: {0..m-1} -> {0..n-1} or None that is ascending (hence injective) where defined."""
    for sigma in itertools.product([None, *range(n)], repeat=m):
        matched = [j for j in sigma if j is not None]
        if all(x < y for x, y in itertools.pairwise(matched)):
            yield sigma


def injective_maps(p, q):
    """Every tau: {0..p-1} -> {0..q-1} or None that is injective where defined."""
    for tau in itertools.product([None, *range(q)], repeat=p):
        matched = [k for k in tau if k is not None]
        if len(set(matched)) == len(matched):
            yield tau


def brute_sequence(a, b):
    """S'(A, B) = max_sigma (sum_i S(a_i, b_sigma(i)) / m) * min(1, m/n)."""
    m, n = len(a), len(b)
    s = [[instruction_similarity(x, y) for y in b] for x in a]
    return max(
        sum(s[i][j] for i, j in enumerate(sigma) if j is not None) / m * min(1, m / n)
        for sigma in ascending_maps(m, n)
    )


def body(e):
    return e.Direct if isinstance(e, Direct) else e.EventBased


def brute_list(a, b):
    """S(A, B) = C(A, B) * S'(A, B), C by its definition."""
    if isinstance(a, Direct) and isinstance(b, Direct):
        c = 1
    elif isinstance(a, EventBased) and isinstance(b, EventBased):
        c = int(list_compatibility(a, b))
    else:
        c = 0
    return c * brute_sequence(body(a).instructions, body(b).instructions)


def brute_response(a, b):
    """S(AA, BB) = max_tau (sum_k S(A_k, B_tau(k)) / p) * min(1, p/q)."""
    p, q = len(a.root), len(b.root)
    s = [[brute_list(x, y) for y in b.root] for x in a.root]
    return max(
        sum(s[k][t] for k, t in enumerate(tau) if t is not None) / p * min(1, p / q)
        for tau in injective_maps(p, q)
    )


# --- random responses from small pools, so that matches are frequent --------

POOL = [
    STOP,
    rotate(90),
    rotate(70),
    rotate(-90),
    rotate(0),
    head(10, 30),
    head(-10, 30),
    head(0, 0),
    local(100, 0),
    local(80, 0),
    glob(250, 750),
    named("Bedroom"),
    named("kitchen"),
    named("garage"),
    speak("Hello"),
    speak("hello"),
    speak("Hallo"),
    speak("beep"),
    wait("yes"),
    wait("no"),
]
EVENTS = [None, None, "PersonDetected", "DangerousStateDetected", topic("doorbell"), topic("Doorbell ")]

instructions = st.sampled_from(POOL)
instruction_lists = st.lists(instructions, min_size=1, max_size=5)
entries = st.builds(
    lambda event, body: entry(event, *body),
    st.sampled_from(EVENTS),
    st.lists(instructions, min_size=1, max_size=4),
)
responses = st.lists(entries, min_size=1, max_size=3).map(Response)


def close(x, y):
    return math.isclose(x, y, rel_tol=0, abs_tol=1e-12)


# --- the thesis' worked examples ----------------------------------------------


@pytest.mark.parametrize(
    ("label", "generated", "expected"),
    [
        pytest.param(
            response(direct(rotate(90)), direct(speak("Hello"))),
            response(direct(speak("Hello")), direct(rotate(90))),
            1.0,
            id="lists-in-any-order",
        ),
        pytest.param(
            # The thesis prints 0.0; its formula gives 1/2 (one of the two matches survives the
            # ascending condition): see docs/metric.md and the test below.
            response(direct(rotate(90), speak("Hello"))),
            response(direct(speak("Hello"), rotate(90))),
            0.5,
            id="instructions-reversed",
        ),
        pytest.param(
            response(direct(rotate(90), speak("Hello"))),
            response(direct(speak("beep"), rotate(90), speak("Hello"))),
            1.0 - 1.0 / 3.0,
            id="one-bad-instruction-added",
        ),
        pytest.param(
            response(direct(rotate(90), speak("Hello"))),
            response(direct(speak("Hello"))),
            0.5,
            id="one-instruction-missing",
        ),
        pytest.param(
            response(direct(rotate(90), local(100, 0), named("Bedroom"), speak("Hello"))),
            response(direct(rotate(70), local(80, 0), named("bedroom"), speak("hello"))),
            1.0,
            id="subtle-differences",
        ),
        pytest.param(
            response(direct(rotate(90))),
            response(direct(rotate(-90))),
            0.0,
            id="too-different",
        ),
    ],
)
def test_worked_examples(label, generated, expected):
    assert response_similarity(generated, label) == pytest.approx(expected)
    assert brute_response(generated, label) == pytest.approx(expected)


def test_the_reversed_example_is_one_half_by_the_formula_not_zero():
    label = [rotate(90), speak("Hello")]
    generated = [speak("Hello"), rotate(90)]
    # sigma = (none, 1): Speaks unmatched, Rotates -> Rotates; or sigma = (2, none): Speaks -> Speaks.
    # Either way the sum is 1, and (1 / 2) * min(1, 2 / 2) = 0.5. Matching both would need 1 -> 2 and
    # 2 -> 1, which is not ascending.
    assert {brute_sequence(generated, label)} == {sequence_similarity(generated, label)} == {0.5}
    assert sequence_similarity(generated, generated) == 1.0


# --- instruction similarity S ---------------------------------------------------


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        pytest.param(STOP, STOP, 1.0, id="stop"),
        pytest.param(STOP, rotate(0), 0.0, id="types-differ"),
        pytest.param(speak("Hello"), wait("yes"), 0.0, id="types-differ-2"),
        pytest.param(rotate(90), rotate(40), 1.0, id="rotate-50-inclusive"),
        pytest.param(rotate(90), rotate(39), 0.0, id="rotate-51"),
        pytest.param(rotate(20), rotate(-20), 0.0, id="rotate-opposite-sign"),
        pytest.param(rotate(0), rotate(0), 1.0, id="rotate-zero"),
        pytest.param(rotate(0), rotate(10), 0.0, id="rotate-sign-of-zero-is-zero"),
        pytest.param(rotate(360), rotate(0), 0.0, id="rotate-not-wrapped"),
        pytest.param(head(10, 30), head(60, 80), 1.0, id="head-within"),
        pytest.param(head(10, 30), head(61, 30), 0.0, id="head-pitch-beyond"),
        pytest.param(head(10, 30), head(10, -10), 0.0, id="head-yaw-sign"),
        pytest.param(head(0, 45), head(5, 45), 0.0, id="head-pitch-zero-vs-positive"),
        pytest.param(head(0, 45), head(0, 90), 1.0, id="head-pitch-zero-both"),
        pytest.param(local(100, 0), local(130, 40), 1.0, id="drive-50cm-inclusive"),
        pytest.param(local(100, 0), local(130, 41), 0.0, id="drive-beyond-50cm"),
        pytest.param(glob(250, 750), glob(250, 800), 1.0, id="drive-global"),
        pytest.param(named("bedroom"), glob(280, 790), 1.0, id="named-vs-global-resolved"),
        pytest.param(named("bedroom"), glob(250, 801), 0.0, id="named-vs-global-too-far"),
        pytest.param(named("Living  Room"), named("living room"), 1.0, id="named-case-and-space"),
        pytest.param(named("kitchen"), named("bathroom"), 0.0, id="named-different-rooms"),
        pytest.param(named("garage"), named("Garage"), 1.0, id="unknown-name-same-name"),
        pytest.param(named("garage"), named("shed"), 0.0, id="unknown-names-differ"),
        pytest.param(named("garage"), glob(0, 0), 0.0, id="unknown-name-vs-global"),
        pytest.param(local(250, 750), glob(250, 750), 0.0, id="local-vs-global"),
        pytest.param(local(250, 750), named("bedroom"), 0.0, id="local-vs-named"),
        pytest.param(wait("yes"), wait("yes"), 1.0, id="wait-same"),
        pytest.param(wait("yes"), wait("no"), 0.0, id="wait-different"),
        pytest.param(speak("Hello"), speak("hello"), 1.0, id="speech-case-insensitive"),
        pytest.param(speak("  Hello \n world "), speak("hello world"), 1.0, id="speech-whitespace"),
        pytest.param(speak("Hello"), speak("Hallo"), 0.8, id="speech-one-substitution"),
        pytest.param(speak("Hello!"), speak("Hello"), 1 - 1 / 6, id="speech-punctuation-kept"),
        pytest.param(speak("ab"), speak("ba"), 0.5, id="speech-transposition-costs-one"),
        pytest.param(speak("ca"), speak("abc"), 1 - 2 / 3, id="speech-unrestricted-damerau"),
        pytest.param(speak("beep"), speak("Hello"), 1 - 4 / 5, id="speech-one-letter-shared"),
        pytest.param(speak(" "), speak("\t"), 1.0, id="speech-both-blank"),
    ],
)
def test_instruction_similarity(a, b, expected):
    assert instruction_similarity(a, b) == pytest.approx(expected)
    assert instruction_similarity(b, a) == pytest.approx(expected)


def test_named_locations_come_from_the_given_map():
    near = {"desk": {"x_cm": 100.0, "y_cm": 100.0}, "chair": {"x_cm": 130.0, "y_cm": 140.0}}
    assert instruction_similarity(named("Desk"), named("chair"), locations=near) == 1.0
    assert instruction_similarity(named("desk"), glob(100, 100), locations=near) == 1.0
    # Without the map "bedroom" is an unknown name: it no longer matches its coordinates.
    assert instruction_similarity(named("bedroom"), glob(250, 750), locations={}) == 0.0
    assert instruction_similarity(named("bedroom"), glob(250, 750)) == 1.0


@pytest.mark.parametrize(
    ("locations", "error"),
    [
        pytest.param([("kitchen", (1, 2))], TypeError, id="not-a-mapping"),
        pytest.param({"kitchen": (1, 2)}, TypeError, id="point-not-a-mapping"),
        pytest.param({"kitchen": {"x_cm": 1.0}}, ValueError, id="missing-y"),
        pytest.param({"kitchen": {"x_cm": 1.0, "y_cm": math.nan}}, ValueError, id="nan"),
        pytest.param({"kitchen": {"x_cm": True, "y_cm": 1.0}}, ValueError, id="bool"),
        pytest.param(
            {"Kitchen": {"x_cm": 1.0, "y_cm": 1.0}, "kitchen": {"x_cm": 9.0, "y_cm": 9.0}},
            ValueError,
            id="names-collide-after-normalising",
        ),
    ],
)
def test_bad_locations_are_refused(locations, error):
    with pytest.raises(error):
        instruction_similarity(STOP, STOP, locations=locations)


# --- list compatibility C and list similarity S(A, B) -------------------------


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        pytest.param(None, None, 1, id="direct-direct"),
        pytest.param(None, "DangerousStateDetected", 0, id="direct-event"),
        pytest.param("PersonDetected", "PersonDetected", 1, id="same-event"),
        pytest.param("PersonDetected", "DangerousStateDetected", 0, id="events-differ"),
        pytest.param(topic("door bell"), topic(" Door  Bell"), 1, id="topic-normalised"),
        pytest.param(topic("doorbell"), topic("door bell"), 0, id="topic-exact-otherwise"),
        pytest.param(topic("PersonDetected"), "PersonDetected", 0, id="topic-vs-event"),
    ],
)
def test_list_compatibility(a, b, expected):
    a, b = entry(a, STOP), entry(b, STOP)
    assert list_compatibility(a, b) == list_compatibility(b, a) == expected


def test_incompatible_lists_score_zero_however_similar_their_instructions():
    assert list_similarity(direct(speak("Hi")), entry("PersonDetected", speak("Hi"))) == 0.0
    assert list_similarity(entry("PersonDetected", speak("Hi")), entry("PersonDetected", speak("Hi"))) == 1.0


def test_extra_lists_are_punished():
    label = response(direct(speak("Hello")))
    generated = response(direct(speak("Hello")), direct(rotate(90)), entry("PersonDetected", STOP))
    assert response_similarity(generated, label) == pytest.approx(1 / 3)
    assert response_similarity(label, generated) == pytest.approx(1 / 3)


# --- score: the convenience for raw LLM output ------------------------------------

LABEL = response(direct(rotate(90), speak("Hello")))


@pytest.mark.parametrize(
    "output",
    [
        pytest.param(None, id="no-output"),
        pytest.param("", id="empty-text"),
        pytest.param("[]", id="empty-response"),
        pytest.param('[{"Direct": {"instructions": []}}]', id="empty-list"),
        pytest.param("I will rotate and say hello.", id="prose"),
        pytest.param('```json\n[{"Direct": {"instructions": ["StartingEmergencyStop"]}}]\n```', id="fenced"),
        pytest.param('[{"Direct": {"instructions": [{"LoomoDances": 1}]}}]', id="unknown-instruction"),
        pytest.param(b"\xff\xfe", id="not-utf8"),
    ],
)
def test_missing_or_unparsable_output_scores_zero(output):
    assert score(output, LABEL) == 0.0


def test_score_parses_text_and_accepts_responses():
    generated = response(direct(speak("beep"), rotate(90), speak("Hello")))
    text = generated.model_dump_json()
    assert (
        score(text, LABEL) == score(text.encode(), LABEL) == score(generated, LABEL) == pytest.approx(2 / 3)
    )


# --- argument validation ----------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "error"),
    [
        pytest.param(
            lambda: instruction_similarity({"LoomoRotates": 90}, STOP), TypeError, id="dict-instruction"
        ),
        pytest.param(lambda: instruction_similarity("Dance", STOP), TypeError, id="unknown-string"),
        pytest.param(lambda: sequence_similarity([], [STOP]), ValueError, id="empty-sequence"),
        pytest.param(lambda: sequence_similarity(STOP, [STOP]), TypeError, id="string-as-sequence"),
        pytest.param(lambda: sequence_similarity([STOP, 3], [STOP]), TypeError, id="bad-element"),
        pytest.param(lambda: list_similarity([STOP], direct(STOP)), TypeError, id="list-not-entry"),
        pytest.param(lambda: list_compatibility(direct(STOP), "Direct"), TypeError, id="entry-type"),
        pytest.param(lambda: response_similarity([direct(STOP)], LABEL), TypeError, id="list-not-response"),
        pytest.param(
            lambda: response_similarity(Response.model_construct([]), LABEL), ValueError, id="empty"
        ),
        pytest.param(lambda: score(42, LABEL), TypeError, id="score-prediction-type"),
        pytest.param(lambda: score(None, "[]"), TypeError, id="score-label-type"),
    ],
)
def test_bad_arguments_are_refused(call, error):
    with pytest.raises(error):
        call()


# --- properties -------------------------------------------------------------------


def test_ascending_maps_are_all_of_them():
    # Ascending partial maps correspond to pairs of equal-size index subsets: C(m + n, m) of them.
    for m, n in itertools.product(range(1, 5), repeat=2):
        assert sum(1 for _ in ascending_maps(m, n)) == math.comb(m + n, m)


@given(instruction_lists, instruction_lists)
@settings(max_examples=300, deadline=None)
def test_alignment_equals_brute_force(a, b):
    assert close(sequence_similarity(a, b), brute_sequence(a, b))


@given(responses, responses)
@settings(max_examples=150, deadline=None)
def test_assignment_equals_brute_force(a, b):
    assert close(response_similarity(a, b), brute_response(a, b))


@given(instructions, instructions)
def test_instruction_similarity_is_symmetric_in_range_and_one_on_identity(a, b):
    s = instruction_similarity(a, b)
    assert 0.0 <= s <= 1.0
    assert s == instruction_similarity(b, a)
    assert instruction_similarity(a, a) == 1.0


@given(instruction_lists, instruction_lists)
@settings(deadline=None)
def test_sequence_similarity_is_symmetric_in_range_and_one_on_identity(a, b):
    s = sequence_similarity(a, b)
    assert 0.0 <= s <= 1.0
    assert close(s, sequence_similarity(b, a))
    assert sequence_similarity(a, a) == 1.0


@given(responses, responses)
@settings(deadline=None)
def test_response_similarity_is_symmetric_in_range_and_one_on_identity(a, b):
    s = response_similarity(a, b)
    assert 0.0 <= s <= 1.0
    assert close(s, response_similarity(b, a))
    assert response_similarity(a, a) == 1.0
    assert score(a.model_dump_json(), b) == s


@given(responses, responses, st.randoms(use_true_random=False))
@settings(deadline=None)
def test_the_order_of_lists_does_not_matter(a, b, random):
    shuffled = list(a.root)
    random.shuffle(shuffled)
    assert close(response_similarity(Response(shuffled), b), response_similarity(a, b))
