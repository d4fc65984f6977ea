"""The bad inputs of tests/bad_inputs.py through the dipp command: every one refused in one line
naming the file (or the option) and the field (a seeded sample here; all of them with -m slow)."""

from __future__ import annotations

import random

import pytest

from tests.bad_inputs import KINDS, OUTCOMES, all_cases, run_case


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    return all_cases(tmp_path_factory.mktemp("bad-inputs").resolve())


def _check(cases) -> None:
    wrong = []
    for c in cases:
        outcome, text = run_case(c)
        assert outcome in OUTCOMES
        if outcome != "refused":
            wrong.append(f"[{outcome}] {c.kind}: {c.name} (expected {c.field}): {text.strip()[:300]}")
    assert not wrong, "\n".join(wrong)


def test_every_kind_is_covered(cases):
    kinds = {c.kind for c in cases}
    assert kinds == set(KINDS) and len(cases) >= 393 + 200


def test_a_sample_of_bad_inputs_is_refused_in_one_line(cases):
    by_kind = {}
    for c in cases:
        by_kind.setdefault(c.kind, []).append(c)
    rng = random.Random(0)
    _check([c for kind in sorted(by_kind) for c in rng.sample(by_kind[kind], min(12, len(by_kind[kind])))])


@pytest.mark.slow
def test_every_bad_input_is_refused_in_one_line(cases):
    _check(cases)
