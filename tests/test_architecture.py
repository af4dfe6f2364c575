"""The package's import structure (docs/design.md section 3), read from the source with ``ast``:
no import cycles between modules or between subpackages, the environment core never imports the
drivers, policies import neither the experiments nor any training code, and importing a driver
loads none of them."""

from __future__ import annotations

import ast
import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("agents", "roundabout_env")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_modules() -> dict[str, Path]:
    return {
        module_name(path): path for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))
    }


def imported_modules(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules ``name`` imports anywhere in its file (module level or in a function).
    ``from a.b import c`` counts as importing ``a.b.c`` when that is a module, else ``a.b``."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            for alias in node.names:
                candidate = f"{source}.{alias.name}"
                found.add(candidate if candidate in known else source)
    return {module for module in found if module in known}


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = project_modules()
    known = set(modules)
    return {name: imported_modules(name, path, known) - {name} for name, path in modules.items()}


def reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, stack = set(), [start]
    while stack:
        for nxt in graph[stack.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                stack.append(nxt)
    return seen


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a list of modules (first == last), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_the_graph_sees_real_imports(graph):
    # The checks below are only as good as the graph: it must hold the imports everyone knows of.
    assert "agents.drivers.branch_and_bound" in graph["agents.drivers.level_k"]
    assert "roundabout_env.config" in graph["roundabout_env.model"]
    assert "agents.drivers.level_k" in graph["agents"]


def test_find_cycle_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycles(graph):
    assert find_cycle(graph) is None, f"import cycle: {' -> '.join(find_cycle(graph))}"


def unit(module: str) -> str:
    """The part of the code a module belongs to: its subpackage (``agents.media.plots`` ->
    ``agents.media``), or the module itself when it sits at the top of its package
    (``agents.cli``, ``roundabout_env.env``, the package ``agents``)."""
    return ".".join(module.split(".")[:2])


def unit_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The import graph between subpackages (and top-level modules): an edge a -> b when a module
    of a imports a module of b."""
    units: dict[str, set[str]] = {unit(name): set() for name in graph}
    for name, imported in graph.items():
        units[unit(name)].update(unit(module) for module in imported if unit(module) != unit(name))
    return units


def test_the_subpackage_graph_sees_real_imports(graph):
    units = unit_graph(graph)
    assert "agents.media" in units["agents.commands"] and "agents.policy" in units["agents.drivers"]
    assert "agents.media" in units["agents.experiments"]  # fig6 draws its figure with media.plots


def test_a_cycle_between_subpackages_is_found_where_the_modules_have_none():
    planted = {
        "agents.media.plots": {"agents.experiments.encounters"},
        "agents.experiments.encounters": set(),
        "agents.experiments.fig6": {"agents.media.plots"},
    }
    assert find_cycle(planted) is None
    assert find_cycle(unit_graph(planted)) == ["agents.experiments", "agents.media", "agents.experiments"]


def test_no_import_cycles_between_subpackages(graph):
    cycle = find_cycle(unit_graph(graph))
    assert cycle is None, f"import cycle between subpackages: {' -> '.join(cycle)}"


def test_the_environment_core_never_imports_agents(graph):
    core = [name for name in graph if name.split(".")[0] == "roundabout_env"]
    offenders = {name: sorted(m for m in graph[name] if m.split(".")[0] == "agents") for name in core}
    assert not {name: found for name, found in offenders.items() if found}


#: Modules a policy is made of: what ``make_policy`` imports for a driver.
POLICY_MODULES = (
    "agents.policy",
    "agents.registry",
    "agents.drivers.tree_search",
    "agents.drivers.branch_and_bound",
    "agents.drivers.level_k",
    "agents.drivers.adaptive",
    "agents.explicit.policy",
    "agents.rl.policy",
    "agents.rl.selfplay_policy",
    "agents.drivers.keyboard",
)
#: What a policy must not depend on: running experiments, training, the command line.
NOT_FOR_POLICIES = (
    "agents.experiments",
    "agents.distill",
    "agents.commands",
    "agents.cli",
    "agents.rl.training",
)


@pytest.mark.parametrize("policy_module", POLICY_MODULES)
def test_policies_import_neither_experiments_nor_training(graph, policy_module):
    reached = reachable(graph, policy_module)
    bad = sorted(m for m in reached if any(m == p or m.startswith(p + ".") for p in NOT_FOR_POLICIES))
    training = sorted(m for m in reached if m in ("agents.rl.warm_start", "agents.rl.training_env"))
    assert not bad + training, f"{policy_module} imports {bad + training}"


@pytest.mark.slow
def test_drivers_and_the_cli_need_neither_torch_nor_sb3():
    """torch and stable-baselines3 are optional extras: only the RL policies and training need them."""
    code = (
        "import sys, agents, agents.cli\n"
        "agents.cli.build_parser()\n"
        "for name in ('adaptive', 'level2', 'mixed', 'random'):\n"
        "    agents.make_policy(name)\n"
        "heavy = sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules)\n"
        "assert not heavy, f'imported {heavy}'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


@pytest.mark.slow
def test_gymnasium_make_needs_no_driver_import_for_a_policy_object():
    code = (
        "import sys, gymnasium, roundabout_env\n"
        "from roundabout_env.gym_env import RoundaboutGymEnv\n"
        "class Still:\n"
        "    def reset(self, agent, config, seed=None): pass\n"
        "    def act(self, observation, info): return 0\n"
        "env = gymnasium.make('roundabout_env/Roundabout-v0', opponent=Still())\n"
        "env.reset(seed=0); env.step(0)\n"
        "assert not [m for m in sys.modules if m == 'agents' or m.startswith('agents.')], 'agents imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_opponent_by_entry_point_and_by_name():
    import gymnasium

    import roundabout_env  # noqa: F401  (registers the env)
    from agents.drivers.level_k import LevelKPolicy
    from agents.policy import RandomPolicy

    by_entry_point = gymnasium.make("roundabout_env/Roundabout-v0", opponent="agents.policy:RandomPolicy")
    assert isinstance(by_entry_point.unwrapped.opponent, RandomPolicy)
    by_name = gymnasium.make("roundabout_env/Roundabout-v0", opponent="level2")
    assert isinstance(by_name.unwrapped.opponent, LevelKPolicy) and by_name.unwrapped.opponent.k == 2
    with pytest.raises(ValueError, match="cannot load policy entry point 'agents.policy:Nope'"):
        gymnasium.make("roundabout_env/Roundabout-v0", opponent="agents.policy:Nope")


#: What importing a driver must not load (docs/design.md section 3).
NOT_FOR_DRIVERS = ("agents.experiments", "agents.media", "agents.distill", "agents.commands", "agents.cli")


@pytest.mark.parametrize("module", ["agents", "agents.drivers.level_k"])
def test_importing_a_driver_loads_no_experiments_media_training_or_cli(module):
    code = (
        f"import sys, {module}\n"
        f"loaded = sorted(m for m in sys.modules if m.startswith({NOT_FOR_DRIVERS!r}))\n"
        "assert not loaded, f'imported {loaded}'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr


def test_the_readme_top_level_imports_work():
    """``from agents import make_policy, run_episode``: run_episode is resolved on first use."""
    import agents
    from agents import make_policy, run_episode
    from agents.experiments.runner import run_episode as runner_run_episode

    assert run_episode is runner_run_episode and make_policy is agents.registry.make_policy
    with pytest.raises(AttributeError, match="module 'agents' has no attribute 'plots'"):
        agents.plots  # noqa: B018


def resolve_dotted(name: str):
    """The object a dotted name such as ``agents.rl.training_env.TrainingReward`` names: the longest
    importable module prefix, then attributes."""
    parts = name.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(name)


def readme_names() -> list[str]:
    """Every dotted ``agents.*`` / ``roundabout_env.*`` name the README mentions, and every name of
    its ``from ... import ...`` lines."""
    text = (ROOT / "README.md").read_text()
    names = set(re.findall(r"(?<![\w/.])((?:agents|roundabout_env)(?:\.[A-Za-z_]\w*)+)", text))
    for module, imported in re.findall(r"from ((?:agents|roundabout_env)[\w.]*) import ([\w, ]+)", text):
        names.update(f"{module}.{name.strip()}" for name in imported.split(",") if name.strip())
    from roundabout_env.gym_env import POLICY_PROVIDERS

    return sorted(names - {POLICY_PROVIDERS})  # an entry-point group, not a Python name


def test_every_name_in_the_readme_resolves():
    names = readme_names()
    assert "agents.rl.features.RoundaboutFeatures" in names and "agents.make_policy" in names  # parsed
    unresolved = []
    for name in names:
        try:
            resolve_dotted(name)
        except (ImportError, AttributeError) as error:
            unresolved.append(f"{name}: {error}")
    assert not unresolved
