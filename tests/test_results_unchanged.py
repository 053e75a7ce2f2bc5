"""The quick studies give the numbers recorded in ``tests/golden/`` (measured times aside).

A refactoring of the engines, the planner, the scoreboard or the report must not move a single
digit of a result.  When a change is meant to change results, rewrite the references with
``python -m tests.golden.make [study ...]`` and say in the change why they moved.
"""

from __future__ import annotations

import difflib

import pytest

from golden.make import HERE, STUDIES, canonical


@pytest.mark.parametrize("name", STUDIES)
def test_quick_study_matches_its_reference(name):
    want = (HERE / f"{name}.json").read_text()
    got = canonical(name)
    if got != want:
        diff = "".join(list(difflib.unified_diff(want.splitlines(True), got.splitlines(True),
                                                 f"golden/{name}.json", "now", n=1))[:60])
        pytest.fail(f"{name}: the quick study's summary changed:\n{diff}")
