"""The questionnaire of thesis appendix A: demographics, experience items, NASA-TLX and the SUS.

The items are defined once here: the survey page is rendered from :func:`questionnaire_json`, answers are
validated by :func:`validate_answers` and scored by :func:`sus_score` / :func:`raw_tlx`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass(frozen=True)
class Item:
    """One question: ``key`` is the stored name, ``values`` the allowed answers, ``labels`` their captions."""

    key: str
    text: str
    values: tuple[int, ...]
    labels: tuple[str, ...] = ()
    #: Captions of the two ends of a scale (shown when ``labels`` is empty).
    anchors: tuple[str, str] = ("", "")
    required: bool = True


@dataclass(frozen=True)
class Section:
    key: str
    title: str
    prompt: str
    items: tuple[Item, ...] = field(default_factory=tuple)


GENDERS = ("woman", "man", "non-binary", "prefer not to disclose", "other")
AGES = ("18-24", "25-34", "35-44", "45-54", "55-64", "65 or higher")
OVERALL = ("Terrible", "Bad", "Okay", "Good", "Fantastic")

#: Experience statements on 1 (not at all) .. 7 (yes, absolutely), thesis Fig. 6.2.
EXPERIENCE_ITEMS: tuple[tuple[str, str], ...] = (
    ("instructions_clear", "The game instructions were clear to me"),
    ("technical_issues", "I encountered many technical issues"),
    ("learned_quickly", "I quickly learned to control the robot"),
    ("encouraged_high_score", "I felt encouraged to achieve a high score"),
    ("camera_not_sufficient", "The visual feedback (camera image) is not sufficient for the game"),
)

#: NASA-TLX subscales (Hart & Staveland), rated 0..100 in steps of 5 (the 21-mark scale), thesis Fig. 6.3.
TLX_ITEMS: tuple[tuple[str, str, tuple[str, str]], ...] = (
    ("tlx_mental", "Mental demand: how mentally demanding was the task?", ("Very low", "Very high")),
    ("tlx_physical", "Physical demand: how physically demanding was the task?", ("Very low", "Very high")),
    (
        "tlx_temporal",
        "Temporal demand: how hurried or rushed was the pace of the task?",
        ("Very low", "Very high"),
    ),
    (
        "tlx_performance",
        "Performance: how successful were you in accomplishing what you were asked to do?",
        ("Perfect", "Failure"),
    ),
    (
        "tlx_effort",
        "Effort: how hard did you have to work to accomplish your level of performance?",
        ("Very low", "Very high"),
    ),
    (
        "tlx_frustration",
        "Frustration: how insecure, discouraged, irritated, stressed and annoyed were you?",
        ("Very low", "Very high"),
    ),
)
TLX_VALUES: tuple[int, ...] = tuple(range(0, 101, 5))

#: The ten SUS statements (Brooke 1996) as worded in the thesis's appendix A, rated 1..5.
SUS_ITEMS: tuple[str, ...] = (
    "I think that I would like to use this system again",
    "I found the system unnecessarily complex",
    "I thought the system was easy to use",
    "I think that I would need the support of a technical person to be able to use this system",
    "I found the various functions in this system were well integrated",
    "I thought there was too much inconsistency in this system",
    "I would imagine that most people would learn to use this system very quickly",
    "I found the system very awkward to use",
    "I felt very confident using the system",
    "I needed to learn a lot of things before I could get going with this system",
)
SUS_KEYS: tuple[str, ...] = tuple(f"sus_{i}" for i in range(1, len(SUS_ITEMS) + 1))

SECTIONS: tuple[Section, ...] = (
    Section(
        "introduction",
        "Introduction",
        "Please choose only one of the following answers.",
        (
            Item("gender", "Which gender do you feel you belong to?", tuple(range(len(GENDERS))), GENDERS),
            Item("age", "What is your age?", tuple(range(len(AGES))), AGES),
        ),
    ),
    Section(
        "experience",
        "Experience",
        "Please choose the appropriate response for each item.",
        (
            Item(
                "overall",
                "How would you rate your overall experience using the system?",
                (1, 2, 3, 4, 5),
                OVERALL,
            ),
            *(
                Item(key, text, tuple(range(1, 8)), anchors=("1 (not at all)", "7 (yes, absolutely)"))
                for key, text in EXPERIENCE_ITEMS
            ),
        ),
    ),
    Section(
        "workload",
        "Workload (NASA-TLX)",
        "Rate the task you just did on each scale.",
        tuple(Item(key, text, TLX_VALUES, anchors=anchors) for key, text, anchors in TLX_ITEMS),
    ),
    Section(
        "usability",
        "Usability",
        "Please rate the system's usability (1 - strongly disagree, 5 - strongly agree).",
        tuple(
            Item(
                key, f"{i}. {text}", (1, 2, 3, 4, 5), anchors=("1 - Strongly Disagree", "5 - Strongly Agree")
            )
            for i, (key, text) in enumerate(zip(SUS_KEYS, SUS_ITEMS, strict=True), start=1)
        ),
    ),
)
ITEMS: dict[str, Item] = {item.key: item for section in SECTIONS for item in section.items}
#: Longest free-text comment stored.
MAX_COMMENT_LENGTH = 2000


class SurveyError(ValueError):
    """An answer sheet that is incomplete or has an out-of-range answer; the message names the item."""


def questionnaire_json() -> dict[str, Any]:
    """The questionnaire as JSON for the survey page."""
    return {"sections": [asdict(section) for section in SECTIONS], "max_comment_length": MAX_COMMENT_LENGTH}


def validate_answers(answers: Any) -> dict[str, Any]:
    """Check a submitted answer sheet; returns the cleaned answers (ints per item, optional ``comment``)."""
    if not isinstance(answers, dict):
        raise SurveyError("answers must be a JSON object of item -> value")
    unknown = sorted(set(answers) - set(ITEMS) - {"comment"})
    if unknown:
        raise SurveyError(f"unknown survey item(s): {', '.join(unknown)}")
    clean: dict[str, Any] = {}
    for key, item in ITEMS.items():
        value = answers.get(key)
        if value is None:
            if item.required:
                raise SurveyError(f"please answer: {item.text!r} ({key})")
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value not in item.values:
            raise SurveyError(f"{key}: {value!r} is not one of the allowed answers {list(item.values)}")
        clean[key] = value
    comment = answers.get("comment")
    if comment is not None:
        if not isinstance(comment, str) or len(comment) > MAX_COMMENT_LENGTH:
            raise SurveyError(f"comment must be text of at most {MAX_COMMENT_LENGTH} characters")
        if comment.strip():
            clean["comment"] = comment.strip()
    return clean


def sus_contributions(answers: dict[str, Any]) -> list[int]:
    """Per-item SUS contributions in 0..4: odd items score - 1, even items 5 - score (Brooke 1996)."""
    out = []
    for i, key in enumerate(SUS_KEYS, start=1):
        score = int(answers[key])
        if not 1 <= score <= 5:
            raise SurveyError(f"{key}: SUS answers are 1..5, got {score}")
        out.append(score - 1 if i % 2 == 1 else 5 - score)
    return out


def sus_score(answers: dict[str, Any]) -> float:
    """The SUS score in 0..100: the sum of the item contributions times 2.5."""
    return 2.5 * sum(sus_contributions(answers))


def raw_tlx(answers: dict[str, Any]) -> float:
    """Raw TLX: the unweighted mean of the six subscales (0..100)."""
    return sum(float(answers[key]) for key, _, _ in TLX_ITEMS) / len(TLX_ITEMS)
