"""Files and runs a user can trust (issue 10): checksummed models, SB3 zips that cannot run code,
resume that never mixes results of different runs, one torch thread, and the checks of the
``reproduce`` / ``tournament`` options."""

from __future__ import annotations

import base64
import json
import os
import pickle
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import roundabout_env
from agents import make_policy
from agents.cli import main
from agents.experiments.encounters import run_encounters
from agents.experiments.tournament import run_tournament
from agents.explicit import DEFAULT_MODEL_PATH, ExplicitModelError, load_model
from agents.explicit.model_file import LEVEL_K_FORMAT, MODEL_FORMAT
from agents.shipped_models import SHIPPED_MODELS

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

MODELS = DEFAULT_MODEL_PATH.parent


def flip_middle(path: Path, count: int = 500) -> None:
    """Invert ``count`` bytes in the middle of a file (in the weights, not the zip directory)."""
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + count] = bytes(b ^ 0xFF for b in data[middle : middle + count])
    path.write_bytes(bytes(data))


# -- 1. checksummed models --------------------------------------------------------------------
def test_flipped_bytes_in_explicit_weights_are_an_error_naming_the_file(tmp_path):
    damaged = tmp_path / "weights.pt"
    shutil.copy(DEFAULT_MODEL_PATH, damaged)
    flip_middle(damaged)
    with pytest.raises(ExplicitModelError, match=f"{damaged}.*(corrupt|SHA-256)"):
        load_model(damaged)


def test_explicit_weights_without_a_checksum_are_refused(tmp_path):
    payload = torch.load(DEFAULT_MODEL_PATH, weights_only=True)
    unsealed = tmp_path / "unsealed.pt"
    torch.save({key: value for key, value in payload.items() if key != "sha256"}, unsealed)
    with pytest.raises(ExplicitModelError, match=f"{unsealed} is corrupt.*SHA-256"):
        load_model(unsealed)
    old = tmp_path / "old.pt"
    torch.save({**payload, "format": "roundabout-explicit-controller/1"}, old)
    with pytest.raises(
        ExplicitModelError, match=f"{old} was written before weights files carried a checksum"
    ):
        load_model(old)


def test_shipped_explicit_weights_carry_their_checksum():
    from agents.explicit.model_file import payload_digest

    payload = torch.load(DEFAULT_MODEL_PATH, weights_only=True)
    assert payload["sha256"] == payload_digest(payload)
    assert load_model().path == str(DEFAULT_MODEL_PATH)


@pytest.mark.parametrize("name", sorted(SHIPPED_MODELS))
def test_every_shipped_model_loads_and_drives(name):
    """Every model of the manifest loads (the SB3 zips through the restricted unpickler, with the
    class paths their pickles store) and acts on a real observation."""
    env = roundabout_env.parallel_env()
    observations, infos = env.reset(seed=0)
    policy = make_policy(name)
    policy.reset("car_0", env.config, seed=0)
    assert policy.act(observations["car_0"], infos["car_0"]) in range(env.config.n_actions)


def test_manifest_matches_the_shipped_models():
    from agents.checksums import MANIFEST_NAME, SHIPPED_FILES, manifest_text, mismatches

    assert mismatches() == []
    assert (MODELS / MANIFEST_NAME).read_text() == manifest_text()
    assert sorted(SHIPPED_FILES) == sorted(p.name for p in MODELS.iterdir() if p.suffix in (".pt", ".zip"))
    assert main(["checksums"]) == 0


@pytest.mark.parametrize("name", sorted(model.file for model in SHIPPED_MODELS.values()))
def test_a_damaged_shipped_model_is_refused_before_it_is_read(tmp_path, monkeypatch, name):
    """A copy of the models folder stands in for the package's: the manifest beside it is checked."""
    import stable_baselines3

    for entry in MODELS.iterdir():
        if entry.is_file():
            shutil.copy(entry, tmp_path / entry.name)
    flip_middle(tmp_path / name)

    def never(*args, **kwargs):
        raise AssertionError("stable-baselines3 read a model that fails its checksum")

    monkeypatch.setattr(stable_baselines3.PPO, "load", never)
    monkeypatch.setattr(stable_baselines3.DQN, "load", never)
    if name.endswith(".pt"):  # the explicit controller's or the distilled level-k drivers' nets
        kind = MODEL_FORMAT if name == "explicit.pt" else LEVEL_K_FORMAT
        with pytest.raises(ExplicitModelError, match=f"{tmp_path / name} is damaged or was replaced"):
            load_model(tmp_path / name, kind=kind)
    else:
        with pytest.raises(ValueError, match=f"{tmp_path / name} is damaged or was replaced"):
            make_policy("sb3", path=tmp_path / name)
    assert main(["checksums"]) == 0  # the package's own files are untouched


def test_checksums_update_rewrites_the_manifest(tmp_path, monkeypatch):
    from agents import checksums

    for entry in MODELS.iterdir():
        if entry.is_file():
            shutil.copy(entry, tmp_path / entry.name)
    (tmp_path / checksums.MANIFEST_NAME).write_text("0" * 64 + "  ppo_mixed.zip\n")
    monkeypatch.setattr(checksums, "MODELS_DIR", tmp_path)
    assert main(["checksums"]) == 2
    assert main(["checksums", "--update"]) == 0
    assert main(["checksums"]) == 0
    assert (tmp_path / checksums.MANIFEST_NAME).read_text() == (MODELS / checksums.MANIFEST_NAME).read_text()


# -- 2. SB3 zips cannot run code --------------------------------------------------------------
class _RunsACommand:
    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return (os.system, (self.command,))


def evil_copy(tmp_path: Path, marker: Path) -> Path:
    """The shipped PPO zip with a pickled os.system call as its policy_kwargs."""
    evil = tmp_path / "evil.zip"
    with zipfile.ZipFile(MODELS / "ppo_mixed.zip") as source, zipfile.ZipFile(evil, "w") as target:
        for item in source.infolist():
            content = source.read(item)
            if item.filename == "data":
                data = json.loads(content)
                data["policy_kwargs"] = {
                    ":serialized:": base64.b64encode(pickle.dumps(_RunsACommand(f"touch {marker}"))).decode()
                }
                content = json.dumps(data).encode()
            target.writestr(item, content)
    return evil


def test_a_pickled_call_in_an_sb3_zip_is_refused_not_run(tmp_path, capsys):
    marker = tmp_path / "ran"
    evil = evil_copy(tmp_path, marker)
    with pytest.raises(
        ValueError, match=f"{evil}: the entry 'policy_kwargs' .* asks to call (posix|os)\\.system.*trust"
    ):
        make_policy("sb3", path=evil)
    assert (
        main(
            [
                "tournament",
                "--policies",
                f"sb3:{evil}",
                "--opponents",
                "random",
                "--episodes",
                "1",
                "--out",
                str(tmp_path / "t"),
                "--no-progress-bar",
            ]
        )
        == 2
    )
    assert "asks to call" in capsys.readouterr().err
    assert not marker.exists()


def test_the_restricted_loader_gives_the_same_model(tmp_path):
    from agents.rl.model_file import load_model

    copy = tmp_path / "ppo.zip"
    shutil.copy(MODELS / "ppo_mixed.zip", copy)
    safe, trusted = load_model(copy), load_model(copy, allow_pickle=True)
    for key, value in safe.policy.state_dict().items():
        assert torch.equal(value, trusted.policy.state_dict()[key])
    assert (
        safe.observation_space == trusted.observation_space
        and safe.policy_kwargs.keys() == trusted.policy_kwargs.keys()
    )


# -- 3. resume refuses results of other settings ---------------------------------------------
def test_tournament_refuses_pairings_of_other_settings(tmp_path, capsys):
    run_tournament("random", 3, tmp_path, progress=False)
    (tmp_path / "tournament.json").unlink()
    before = (tmp_path / "pairings.jsonl").read_bytes()
    with pytest.raises(
        ValueError,
        match=r"pairings.jsonl line 1 holds results of another run "
        r"\(episodes: 3 in the file, 2 now\).*--overwrite",
    ):
        run_tournament("random", 2, tmp_path, progress=False)
    assert (tmp_path / "pairings.jsonl").read_bytes() == before
    assert (
        main(
            [
                "tournament",
                "--policies",
                "random",
                "--episodes",
                "2",
                "--out",
                str(tmp_path),
                "--no-progress-bar",
            ]
        )
        == 2
    )
    assert "episodes: 3 in the file, 2 now" in capsys.readouterr().err
    assert (
        main(
            [
                "tournament",
                "--policies",
                "random",
                "--episodes",
                "2",
                "--out",
                str(tmp_path),
                "--no-progress-bar",
                "--overwrite",
            ]
        )
        == 0
    )
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["resumed_pairings"] == 0 and results["rows"][0]["episodes"] == 2


@pytest.mark.slow
def test_reproduce_refuses_records_of_another_ego(tmp_path, capsys):
    run_encounters("level0", [0, 1], tmp_path / "encounters_level0.jsonl")
    shutil.copy(tmp_path / "encounters_level0.jsonl", tmp_path / "encounters_level1.jsonl")
    before = (tmp_path / "encounters_level1.jsonl").read_bytes()
    command = ["reproduce", "--episodes", "2", "--ego", "level1", "--out", str(tmp_path), "--skip-fig3"]
    assert main(command) == 2
    error = capsys.readouterr().err
    assert (
        "encounters_level1.jsonl line 1 holds results of another run (ego: 'level0' in the file, 'level1' "
        "now)" in error
    )
    assert (tmp_path / "encounters_level1.jsonl").read_bytes() == before and not (
        tmp_path / "results.json"
    ).exists()
    assert main(command + ["--overwrite"]) == 0
    lines = [json.loads(line) for line in (tmp_path / "encounters_level1.jsonl").read_text().splitlines()]
    assert [(r["ego"], r["seed"]) for r in lines] == [("level1", 0), ("level1", 1)]


def test_records_carry_their_settings(tmp_path):
    record = run_encounters("level0", [0], tmp_path / "e.jsonl")[0]
    assert record["settings"] == {
        "ego": "level0",
        "opponent": "mixed",
        "config_hash": roundabout_env.RoundaboutConfig().config_hash(),
        "package_version": roundabout_env.__version__,
        "model": None,
    }


# -- 4. lines that are not records -----------------------------------------------------------
@pytest.mark.parametrize("junk", ["123\n", '{"ego": "level2"}', '{"seed": 1, "outcome": "succ'])
def test_a_line_that_is_not_a_record_is_dropped_with_a_warning(tmp_path, junk):
    path = tmp_path / "encounters_level0.jsonl"
    done = run_encounters("level0", [0], path)
    with path.open("a") as sink:
        sink.write(junk)
    with pytest.warns(UserWarning, match=f"{path}: dropped line"):
        records = run_encounters("level0", [0, 1], path)
    assert records[0] == done[0] and records[1]["seed"] == 1
    assert [json.loads(line)["seed"] for line in path.read_text().splitlines()] == [0, 1]


# -- 5. one torch thread ----------------------------------------------------------------------
@pytest.mark.parametrize(
    "code",
    [
        "import gymnasium, roundabout_env; gymnasium.make(roundabout_env.ENV_ID, opponent='ppo')",
        "import agents; agents.make_policy('explicit')",
    ],
)
@pytest.mark.slow
def test_a_policy_that_runs_a_net_holds_torch_to_one_thread(code):
    environment = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    check = f"{code}; import torch; assert torch.get_num_threads() == 1, torch.get_num_threads()"
    subprocess.run([sys.executable, "-c", check], check=True, env=environment)


# -- 7. the sb3 policies' arguments and calls -------------------------------------------------
def test_sb3_policy_arguments_and_calls_are_checked():
    with pytest.raises(
        TypeError,
        match=r"policy 'ppo' is the shipped model and takes no \['path'\].*make_policy\('sb3', path=FILE\)",
    ):
        make_policy("ppo", path="x")
    with pytest.raises(TypeError, match="deterministic must be True or False, got 'no'"):
        make_policy("dqn", deterministic="no")
    policy = make_policy("ppo")
    env = roundabout_env.parallel_env()
    observations, infos = env.reset(seed=0)
    with pytest.raises(RuntimeError, match=r"ppo: act\(\) before reset\(\)"):
        policy.act(observations["car_0"], infos["car_0"])
    with pytest.raises(TypeError, match="ppo: reset needs the env's RoundaboutConfig, got NoneType"):
        policy.reset("car_0", None)
    policy.reset("car_0", env.config, seed=0)
    with pytest.raises(ValueError, match="ppo: info lacks"):
        policy.act(observations["car_0"], {})
    assert 0 <= policy.act(observations["car_0"], infos["car_0"]) < 6


# -- 9. reproduce / tournament options ------------------------------------------------------
@pytest.mark.parametrize(
    "options, message",
    [
        (["--workers", "0"], "--workers must be >= 1, got 0"),
        (["--ego", "level1,level1"], "--ego must name each ego policy once"),
        (["--ego", "nobody"], "unknown policy 'nobody'"),
    ],
)
def test_bad_reproduce_options_are_one_line_errors_before_any_file(tmp_path, capsys, options, message):
    out = tmp_path / "out"
    assert main(["reproduce", "--episodes", "1", "--out", str(out), "--skip-fig3", *options]) == 2
    error = capsys.readouterr().err
    assert message in error and len(error.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("command", ["reproduce", "tournament", "checksums"])
def test_help_has_no_escapes_or_empty_defaults(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    assert "%%" not in text and "(default: None)" not in text and "(default: False)" not in text


# -- 10. packaging ------------------------------------------------------------------------------
def test_the_license_file_matches_pyproject():
    import re

    root = Path(__file__).resolve().parent.parent
    declared = re.search(
        r'^license = \{ text = "([^"]+)" \}', (root / "pyproject.toml").read_text(), re.MULTILINE
    ).group(1)
    assert (root / "LICENSE").read_text().splitlines()[0] == f"{declared} License"


def test_saved_results_carry_the_model_file_they_were_played_with():
    """A reproduce record of a policy that drives with a model file names that file's checksum."""
    from agents.experiments.encounters import encounter_settings

    assert encounter_settings("explicit")["model"] == load_model().payload["sha256"]
    assert encounter_settings("level1")["model"] is None


def test_tournament_refuses_pairings_played_with_other_weights_at_the_same_path(tmp_path):
    """The same spec ``sb3:PATH`` with another model file behind it is another run: refused."""
    from agents.rl.model_file import shipped_model_path

    model = tmp_path / "model.zip"
    shutil.copy(shipped_model_path("ppo"), model)
    out = tmp_path / "run"
    spec = f"sb3:{model}"
    run_tournament(spec, 1, out, opponents="random", progress=False)
    shutil.copy(shipped_model_path("dqn"), model)  # other weights, same name
    with pytest.raises(ValueError, match="models"):
        run_tournament(spec, 1, out, opponents="random", progress=False)
    assert (
        run_tournament(spec, 1, out, opponents="random", progress=False, overwrite=True)["rows"][0][
            "episodes"
        ]
        == 1
    )
