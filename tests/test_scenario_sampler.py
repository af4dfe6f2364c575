"""The random encounters are the recorded ones: every seed of tests/fixtures/scenario_digests.json
(recorded from commit 6daffaf, before the N-car sampler was compiled; never re-recorded to make a
change pass) draws the same poses and routes and leaves the generator in the same state."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

_SCRIPT = Path(__file__).parent / "fixtures" / "make_scenario_digests.py"
_spec = importlib.util.spec_from_file_location("make_scenario_digests", _SCRIPT)
fixture = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fixture)

RECORD = json.loads(fixture.FIXTURE.read_text())


def test_fixture_is_the_recorded_one():
    assert RECORD["recorded_from"] == fixture.RECORDED_FROM and RECORD["block"] == fixture.BLOCK
    assert list(RECORD["groups"]) == [fixture.group_name(*group) for group in fixture.GROUPS]
    assert sum(count for _, _, count in fixture.GROUPS) == 9_830


@pytest.mark.parametrize("group", fixture.GROUPS, ids=[fixture.group_name(*g) for g in fixture.GROUPS])
def test_random_scenarios_and_generator_state_are_the_recorded_ones(group):
    recorded = RECORD["groups"][fixture.group_name(*group)]
    played = fixture.group_digests(*group)
    first = group[1]
    differing = [first + k * fixture.BLOCK for k, (a, b) in enumerate(zip(played, recorded)) if a != b]
    assert len(played) == len(recorded) and not differing, f"blocks of {fixture.BLOCK} seeds from {differing}"
