"""The two-car game is unchanged bit for bit: the default env replays the episodes recorded from
commit ca7cc7d (tests/fixtures/make_n2_fixture.py; never re-recorded to make a change pass)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

_SCRIPT = Path(__file__).parent / "fixtures" / "make_n2_fixture.py"
_spec = importlib.util.spec_from_file_location("make_n2_fixture", _SCRIPT)
fixture = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fixture)


@pytest.fixture(scope="module")
def record():
    with np.load(fixture.FIXTURE) as data:
        return {key: data[key] for key in data.files}


def _episode(record, e: int) -> dict:
    lo, hi = record["offsets"][e], record["offsets"][e + 1]
    return {key: record[key][lo:hi] for key in fixture.PER_STEP}


def _assert_episode(played: dict, recorded: dict, e: int, record) -> None:
    where = f"episode {e} (pairing {fixture.PAIRINGS[record['pairing'][e]]}, seed {record['seed'][e]})"
    for key in fixture.PER_STEP:
        assert played[key].shape == recorded[key].shape, f"{where}: {key} shape"
        assert played[key].dtype == recorded[key].dtype, f"{where}: {key} dtype"
        assert np.array_equal(played[key], recorded[key], equal_nan=key in ("rewards", "features", "obs")), (
            f"{where}: {key} differs"
        )
    assert np.array_equal(played["initial"], record["initial"][e]), f"{where}: initial state"
    assert played["results"].tolist() == record["results"][e].tolist(), f"{where}: results"
    assert played["outcome"] == record["outcome"][e], f"{where}: outcome"
    assert played["digest"] == record["digest"][e], f"{where}: observations or infos differ (digest)"


def test_fixture_is_the_recorded_one(record):
    assert str(record["recorded_from"]) == fixture.RECORDED_FROM
    assert len(record["seed"]) == len(fixture.episodes()) == 212
    # the record spans several outcomes, so the replay exercises every end rule
    assert {"success", "collision", "off_road", "deadlock"} <= set(record["outcome"].tolist())


@pytest.mark.slow
def test_parallel_env_replays_recorded_actions_bit_for_bit(record):
    """Every recorded episode, replayed with its recorded actions: poses, rewards, Φ, route
    indices, observations, terminations, results, outcome and a digest over all infos equal."""
    for e, (p, seed) in enumerate(fixture.episodes()):
        car0, car1, scenario, _ = fixture.PAIRINGS[p]
        recorded = _episode(record, e)
        played = fixture.play_parallel(car0, car1, scenario, seed, actions=recorded["actions"])
        _assert_episode(played, recorded, e, record)


@pytest.mark.slow
@pytest.mark.parametrize("pairing", [0, 1, 4, 5])
def test_policies_still_choose_the_recorded_actions(record, pairing):
    """The level-k and adaptive drivers, reading the env's observations and infos, make the same
    decisions as before (first 8 seeds of each random pairing, and the fig3 encounters)."""
    car0, car1, scenario, count = fixture.PAIRINGS[pairing]
    for e, (p, seed) in enumerate(fixture.episodes()):
        if p != pairing or seed >= min(count, 8):
            continue
        played = fixture.play_parallel(car0, car1, scenario, seed)
        _assert_episode(played, _episode(record, e), e, record)


@pytest.mark.slow
def test_gymnasium_view_replays_bit_for_bit(record):
    """The Gymnasium view with its default opponent, car_0 driven by the recorded ego."""
    for g, seed in enumerate(record["gym_seeds"].tolist()):
        lo, hi = record["gym_offsets"][g], record["gym_offsets"][g + 1]
        played = fixture.play_gym(seed)
        for key in fixture.GYM_PER_STEP:
            assert np.array_equal(played[key], record[f"gym_{key}"][lo:hi]), f"gym seed {seed}: {key}"
        assert played["outcome"] == record["gym_outcome"][g], f"gym seed {seed}: outcome"
        assert played["digest"] == record["gym_digest"][g], f"gym seed {seed}: observations or infos"
