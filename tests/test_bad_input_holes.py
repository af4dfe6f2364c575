"""The holes of issue 26: tracebacks, silent wrong results, a hang and errors that did not say what
is allowed. Each test fails on the code before the fix."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import roundabout_env
from agents import make_policy
from agents.cli import build_parser, main
from agents.errors import UsageError
from roundabout_env import RoundaboutConfig

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / "agents" / "models"
GYM_ID = "roundabout_env/Roundabout-v0"


def one_line_error(capsys, command: str) -> str:
    """The stderr of a command that failed with a user error: one line, prefixed by the command."""
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and error.startswith(f"{command}: "), error
    return error


@pytest.fixture
def no_encounter(monkeypatch):
    """Fail the test if any encounter is played (the checks must come first)."""
    import agents.experiments.encounters as encounters
    import agents.experiments.runner as runner

    def never(*args, **kwargs):
        raise AssertionError("an encounter was played before the input was checked")

    monkeypatch.setattr(runner, "run_episode", never)
    monkeypatch.setattr(encounters, "run_encounters", never)
    monkeypatch.setattr(encounters, "run_encounter", never)


#: Options that keep a command short, should the check under test come too late (the old code).
FEW = {
    "reproduce": ["--episodes", "1", "--ego", "level1", "--skip-fig3", "--skip-fig6"],
    "train-rl": ["--timesteps", "64", "--n-envs", "2", "--demo-episodes", "0", "--eval-freq", "0"],
}


# -- tracebacks --------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["reproduce", "train-rl"])
def test_an_output_folder_that_is_a_file_is_refused_first(tmp_path, capsys, no_encounter, command):
    a_file = tmp_path / "hostname"
    a_file.write_text("x\n")
    assert main([command, "--out", str(a_file), *FEW[command]]) == 2
    assert f"--out {a_file} is a file; give a folder" in one_line_error(capsys, command)
    assert a_file.read_text() == "x\n"


def test_distill_dataset_refuses_an_output_folder_that_is_a_file(tmp_path, capsys):
    a_file = tmp_path / "data"
    a_file.write_text("x\n")
    assert main(["distill", "dataset", "--out", str(a_file), "--states", "10"]) == 2
    assert f"--out {a_file} is a file; give a folder" in one_line_error(capsys, "distill")


def test_an_output_folder_that_cannot_be_made_is_refused_first(capsys, no_encounter):
    assert main(["reproduce", "--episodes", "1", "--out", "/proc/x", "--skip-fig3"]) == 2
    assert "--out /proc/x: cannot create the folder" in one_line_error(capsys, "reproduce")


def test_record_refuses_a_frame_size_it_cannot_hold():
    parser = build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args(["record", "--size", "99999"])
    assert parser.parse_args(["record", "--size", "4096x64"]).size == (4096, 64)


@pytest.mark.parametrize(
    ("out", "message"),
    [("movie.txt", "must end in .mp4, .gif, .png, got '.txt'"), ("missing/x.mp4", "does not exist")],
)
def test_record_checks_its_output_before_it_plays(tmp_path, capsys, no_encounter, out, message):
    assert main(["record", "--out", str(tmp_path / out)]) == 2
    assert message in one_line_error(capsys, "record")


def test_demo_with_one_car(tmp_path, capsys):
    out = tmp_path / "one.png"
    assert main(["demo", "--cars", "1", "--car0", "level0", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "car_1: -" in printed and "outcome: success" in printed and out.stat().st_size > 0


def test_demo_of_two_cars_draws_the_belief_bar_and_the_banner(tmp_path, monkeypatch):
    """The README and `demo --help` promise both; the 2-car demo drew the env's plain frames."""
    from roundabout_env.rendering import RoundaboutRenderer

    drawn = []
    draw = RoundaboutRenderer.draw

    def spy(self, *args, **kwargs):
        drawn.append(kwargs)
        return draw(self, *args, **kwargs)

    monkeypatch.setattr(RoundaboutRenderer, "draw", spy)
    assert main(["demo", "--car1", "level2", "--out", str(tmp_path / "demo.png")]) == 0
    assert drawn and all(set(call.get("beliefs") or {}) == {"car_0"} for call in drawn)
    assert [call.get("banner") for call in drawn][-1].startswith(("success", "collision", "off road"))
    assert all(call.get("banner") is None for call in drawn[:-1])


def _eval_run(folder: Path, rows: str, train_json: str | None = None) -> Path:
    folder.mkdir()
    (folder / "eval.csv").write_text("timesteps,success_rate\n" + rows)
    if train_json is not None:
        (folder / "train.json").write_text(train_json)
    return folder


def test_plot_training_refuses_a_reference_that_is_not_a_rate(tmp_path, capsys):
    run = _eval_run(tmp_path / "run", "1000,0.5\n")
    for reference in ("x=abc", "x=1.5"):
        assert (
            main(["plot-training", f"a={run}", "--reference", reference, "--out", str(tmp_path / "c.png")])
            == 2
        )
        assert f"--reference {reference}: the rate must be a number in [0, 1]" in one_line_error(
            capsys, "plot-training"
        )
    assert not (tmp_path / "c.png").exists()


@pytest.mark.parametrize("rate", ["1.5", "nan", "-0.1", "abc"])
def test_eval_rates_outside_0_1_are_refused_naming_the_line(tmp_path, capsys, rate):
    run = _eval_run(tmp_path / "run", f"1000,0.5\n2000,{rate}\n")
    assert main(["plot-training", f"a={run}", "--out", str(tmp_path / "c.png")]) == 2
    error = one_line_error(capsys, "plot-training")
    assert "eval.csv' line 3" in error and "a rate in [0, 1]" in error and repr(rate) in error


def test_a_damaged_train_json_is_named(tmp_path, capsys):
    run = _eval_run(tmp_path / "run", "1000,0.5\n", train_json='{"settings": {"eval_')
    assert main(["plot-training", f"a={run}", "--out", str(tmp_path / "c.png")]) == 2
    assert f"{run / 'train.json'} is not valid JSON" in one_line_error(capsys, "plot-training")


def test_a_damaged_session_json_is_named(tmp_path, capsys):
    (tmp_path / "s1").mkdir()
    (tmp_path / "s1" / "session.json").write_text("{not json")
    assert main(["score-sessions", str(tmp_path)]) == 2
    assert f"{tmp_path / 's1' / 'session.json'} is not valid JSON" in one_line_error(capsys, "score-sessions")


# -- silent wrong results ---------------------------------------------------------------------
def test_a_missing_manifest_of_the_shipped_models_is_an_error(tmp_path, monkeypatch, capsys):
    """Deleting SHA256SUMS must not turn the check off (a copy of the folder stands in for it)."""
    from agents import checksums

    folder = tmp_path.resolve()
    for entry in MODELS.iterdir():
        if entry.is_file() and entry.name != checksums.MANIFEST_NAME:
            shutil.copy(entry, folder / entry.name)
    monkeypatch.setattr(checksums, "MODELS_DIR", folder)
    with pytest.raises(checksums.ChecksumError, match=f"the manifest {folder / 'SHA256SUMS'} .* is missing"):
        make_policy("sb3", path=folder / "ppo_mixed.zip")
    assert main(["checksums"]) == 2
    error = one_line_error(capsys, "checksums")
    assert f"{folder / 'SHA256SUMS'}" in error and "missing" in error and "Errno" not in error


def _records(path: Path, outcomes: list[tuple[int, str]]) -> None:
    """Records of ``(seed, outcome)`` written as ``reproduce`` writes them (other fields left empty)."""
    from agents.experiments.encounters import RECORD_FIELDS, encounter_file

    store = encounter_file(path, "level1")
    for seed, outcome in outcomes:
        store.append({**dict.fromkeys(RECORD_FIELDS), "seed": seed, "outcome": outcome})


def test_a_duplicated_record_with_another_outcome_is_refused_naming_the_seed(tmp_path):
    from agents.experiments.encounters import load_records
    from agents.experiments.records import DuplicateRecordError

    path = tmp_path / "encounters_level1.jsonl"
    _records(path, [(0, "success"), (1, "success"), (2, "success"), (2, "collision")])
    with pytest.raises(DuplicateRecordError, match=r"two different records of seed 2 \(lines 3 and 4"):
        load_records(path, "level1")


def test_a_repeated_identical_record_is_counted_once_with_a_warning(tmp_path):
    from agents.experiments.encounters import load_records

    path = tmp_path / "encounters_level1.jsonl"
    _records(path, [(0, "success"), (1, "success"), (2, "success"), (2, "success")])
    with pytest.warns(UserWarning, match=r"line 4 repeats the record of seed 2 \(line 3\)"):
        records = load_records(path, "level1")
    assert sorted(records) == [0, 1, 2] and len(path.read_text().splitlines()) == 3
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_records(path, "level1")  # the copy is gone from the file


def test_one_run_per_output_folder(tmp_path, capsys, no_encounter):
    """A real second process holds the folder: refused while it lives, taken over once it is dead."""
    from agents.outputs import LOCK_NAME, folder_lock

    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time\nfrom agents.outputs import folder_lock\n"
            f"with folder_lock({str(tmp_path)!r}):\n    print('held', flush=True)\n    time.sleep(120)\n",
        ],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        assert (tmp_path / LOCK_NAME).read_text().strip() == str(holder.pid)
        for command in (
            ["reproduce", "--episodes", "1", "--ego", "level1", "--skip-fig3", "--skip-fig6"],
            ["tournament", "--policies", "level1", "--episodes", "1"],
        ):
            assert main([*command, "--out", str(tmp_path)]) == 2
            error = one_line_error(capsys, command[0])
            assert f"{tmp_path} is in use by another run (process {holder.pid}" in error
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert (tmp_path / LOCK_NAME).exists()  # a killed run leaves its lock behind
    with pytest.warns(UserWarning, match=f"taking over the lock of process {holder.pid}"):
        with folder_lock(tmp_path) as lock:
            assert lock.read_text().strip() == str(os.getpid())
    assert not (tmp_path / LOCK_NAME).exists()


def test_a_policy_list_may_name_a_policy_once_and_has_no_empty_items(tmp_path, capsys, no_encounter):
    from agents.experiments.opponents import parse_opponents
    from agents.experiments.tournament import parse_specs

    with pytest.raises(ValueError, match=r"\['level0'\] repeated"):
        parse_specs("level0,level0")
    with pytest.raises(ValueError, match="an empty item"):
        parse_opponents("level1,,level2")
    assert main(["tournament", "--policies", "level0,level0", "--episodes", "1", "--out", str(tmp_path)]) == 2
    assert "policies must name each policy once" in one_line_error(capsys, "tournament")
    assert main(["reproduce", "--episodes", "1", "--opponent", "level1,,level2", "--out", str(tmp_path)]) == 2
    assert "an empty item" in one_line_error(capsys, "reproduce")
    assert list(tmp_path.iterdir()) == []


def test_an_unknown_opponent_is_refused_at_make_time_even_without_other_cars():
    with pytest.raises(ValueError, match="unknown policy 'nosuch'"):
        gymnasium.make(GYM_ID, config={"n_cars": 1}, opponent="nosuch")
    assert gymnasium.make(GYM_ID, config={"n_cars": 1}, opponent="level1").unwrapped.opponents == []


def test_a_parameter_the_config_rules_out_is_refused_before_any_work(tmp_path, capsys, no_encounter):
    from agents.experiments.opponents import parse_opponents

    with pytest.raises(ValueError, match="at most the config's v_max = 5 m/s, got speed=99"):
        parse_opponents("gap-acceptance:speed=99", RoundaboutConfig())
    env = gymnasium.make(GYM_ID, opponent="gap-acceptance:speed=99")
    with pytest.raises(ValueError, match="v_max = 5 m/s"):
        env.reset(seed=0)
    assert (
        main(
            ["reproduce", "--episodes", "1", "--opponent", "gap-acceptance:speed=99", "--out", str(tmp_path)]
        )
        == 2
    )
    assert "v_max = 5 m/s" in one_line_error(capsys, "reproduce")
    tournament = ["tournament", "--policies", "level1", "--opponents", "gap-acceptance:speed=99"]
    assert main([*tournament, "--episodes", "1", "--out", str(tmp_path)]) == 2
    assert "v_max = 5 m/s" in one_line_error(capsys, "tournament")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("--gamma", "2", "gamma must be a discount factor in (0, 1], got 2.0"),
        ("--gamma", "0", "gamma must be a discount factor in (0, 1], got 0.0"),
        ("--learning-rate", "nan", "learning_rate must be a number > 0, got nan"),
        ("--reward-scale", "inf", "reward_scale must be a finite number, got inf"),
    ],
)
def test_train_rl_settings_are_checked_before_training(tmp_path, capsys, option, value, message):
    assert main(["train-rl", *FEW["train-rl"], option, value, "--out", str(tmp_path / "run")]) == 2
    assert message in one_line_error(capsys, "train-rl")
    assert not (tmp_path / "run").exists()


# -- a hang -----------------------------------------------------------------------------------
def test_a_ray_address_where_nothing_listens_gives_up_naming_it(tmp_path):
    """127.0.0.1:1 (a closed port on this machine): Ray itself retried for minutes."""
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "agents.cli",
            "tournament",
            "--backend",
            "ray",
            "--address",
            "127.0.0.1:1",
            "--policies",
            "random",
            "--episodes",
            "1",
            "--out",
            str(tmp_path / "t"),
        ],  # fmt: skip
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert done.returncode == 2, done.stderr
    assert "tournament: cannot reach a Ray cluster at 127.0.0.1:1" in done.stderr
    assert not (tmp_path / "t").exists()


# -- errors that say what is allowed ----------------------------------------------------------
@pytest.mark.parametrize(
    ("spec", "fragments"),
    [
        (
            "quantal:tau=-1",
            ["policy 'quantal' does not take ['tau']", "k (default 1:", "temperature (default 1.0: τ > 0"],
        ),
        ("noisy:eps=2", ["does not take ['eps']", "epsilon (default 0.1: ε in [0, 1]"]),
        (
            "gap-acceptance:gap=abc",
            ["does not take ['gap']", "critical_gap (default 4.0:", "speed (default 4.0:"],
        ),
        ("level-k", ["policy 'level-k' needs ['k']", "k (required: the level, an integer k >= 0"]),
        ("random:x=1", ["policy 'random' does not take ['x']; it takes no parameters"]),
    ],
)
def test_a_bad_parameter_lists_what_the_policy_takes(spec, fragments):
    for make in (make_policy, lambda s: gymnasium.make(GYM_ID, opponent=s)):
        with pytest.raises(TypeError) as caught:
            make(spec)
        for fragment in fragments:
            assert fragment in str(caught.value), f"{fragment!r} not in {caught.value}"


def test_specs_are_taken_wherever_a_policy_name_is():
    assert make_policy("quantal:k=2:temperature=0.5").params == {"k": 2, "temperature": 0.5}
    env = gymnasium.make(GYM_ID, opponent="quantal:k=2")
    assert env.unwrapped.opponent.params["k"] == 2
    env.reset(seed=1)
    env.step(0)
    envs = gymnasium.make_vec(GYM_ID, num_envs=2, opponent="level-k:k=2")
    assert envs.unwrapped.opponent.name == "level2"
    envs.reset(seed=3)
    envs.step(np.zeros(2, dtype=np.int64))
    with pytest.raises(ValueError, match="both give"):
        make_policy("quantal:k=2", k=1)


def test_a_vector_reset_seed_that_is_not_a_sequence_says_what_is_allowed():
    envs = gymnasium.make_vec(GYM_ID, num_envs=2)
    with pytest.raises(
        TypeError, match=r"seed must be a non-negative int, a sequence of 2 seeds .* got 2\.5"
    ):
        envs.reset(seed=2.5)


def test_distill_train_checks_its_options_before_loading_the_data(tmp_path, capsys):
    assert main(["distill", "train", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "w.pt"),
                 "--epochs", "0"]) == 2  # fmt: skip
    assert "distill: --epochs must be >= 1, got 0" in one_line_error(capsys, "distill")


def test_a_text_file_as_model_is_one_clear_line_before_any_work(tmp_path, capsys, no_encounter):
    text = tmp_path / "notes.pt"
    text.write_text("these are my notes, not weights\n" * 20)
    assert main(["distill", "agreement", "--episodes", "1", "--model", str(text)]) == 2
    assert f"{text} is corrupt or not a torch weights file" in one_line_error(capsys, "distill")


def test_the_aec_env_refuses_a_bad_action_in_its_own_step():
    env = roundabout_env.env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action for car_0 is 7, out of range"):
        env.step(7)
    assert env.agent_selection == "car_0"  # nothing was stored
    env.step(0)
    env.step(0)


def test_only_a_usage_error_is_one_line_and_a_value_error_of_a_bug_keeps_its_traceback(monkeypatch, capsys):
    import agents.commands.demo as demo

    def bug(args):
        raise ValueError("a bug")

    monkeypatch.setattr(demo, "run", bug)
    with pytest.raises(ValueError, match="a bug"):
        main(["demo"])

    def user_error(args):
        raise UsageError("--x must be >= 1")

    monkeypatch.setattr(demo, "run", user_error)
    assert main(["demo"]) == 2
    assert one_line_error(capsys, "demo") == "demo: --x must be >= 1"


def test_the_readme_says_a_model_of_another_config_is_refused():
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert "the policy warns when the env's config differs" not in readme
    assert "the policy raises `ValueError` when the env's config differs" in readme
