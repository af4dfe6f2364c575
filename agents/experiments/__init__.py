"""Running encounters: the episode runner, the parallel map, the paper's experiment
(:mod:`~agents.experiments.encounters`), tournaments, the recovery sample and the saved records.

The names of the paper's experiment are importable from here, as they were when this was one
module (``from agents.experiments import run_encounters``).
"""

from agents.experiments.encounters import (
    FAILURES,
    OPPONENT,
    RECORD_FIELDS,
    PairedComparison,
    Summary,
    encounter_file,
    encounter_settings,
    load_records,
    markdown_table,
    paired_comparisons,
    paired_table,
    run_encounter,
    run_encounters,
    sign_test_p_value,
    summarise,
    wilson_interval,
)

__all__ = [
    "FAILURES",
    "OPPONENT",
    "RECORD_FIELDS",
    "PairedComparison",
    "Summary",
    "encounter_file",
    "encounter_settings",
    "load_records",
    "markdown_table",
    "paired_comparisons",
    "paired_table",
    "run_encounter",
    "run_encounters",
    "sign_test_p_value",
    "summarise",
    "wilson_interval",
]
