"""The paper's experiments from Python, on fewer encounters than the CLI's 1000 (fast to run).

python examples/reproduce_paper.py            # 100 encounters
roundabout reproduce --episodes 1000          # the full run, resumable, with --workers
"""

import sys
from pathlib import Path

from agents.experiments.encounters import markdown_table, run_encounters, summarise

episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 100
out = Path("reproduce_out")
seeds = list(range(episodes))
adaptive = run_encounters("adaptive", seeds, out / "encounters_adaptive.jsonl")
interactive = {record["seed"] for record in adaptive if record["interactive"]}
summaries = [summarise("adaptive", adaptive, interactive)]
for ego in ("level1", "level2"):
    summaries.append(summarise(ego, run_encounters(ego, seeds, out / f"encounters_{ego}.jsonl"), interactive))
print(markdown_table(summaries))
