"""The report's "Property tests" section: harness.properties at the preset's budget.

The outcomes are deterministic for a seed and the code, so they are kept in the output
cache keyed by the runner's code closure (the properties, their oracles and the kernels
they test): a warm run reads them back, and any change to a kernel runs them again.  A
property that fails is a red row with its counterexample, and the report exits 1.
"""

from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from harness.plan import Preset
from harness.properties.registry import PROPERTIES
from harness.properties.runner import BUDGETS, DEFAULT_SEED, run_properties
from harness.report.outputs import OutputCache


def properties_key(preset: Preset, outputs: OutputCache) -> str:
    return outputs.key({"item": "properties", "budget": BUDGETS[preset.name],
                        "seed": DEFAULT_SEED}, code="harness.properties.runner")


def property_section(preset: Preset, outputs: OutputCache) -> dict:
    """Every property's outcome (harness.properties.runner.run_properties), cached."""
    key = properties_key(preset, outputs)
    cached = outputs.load(key, Path("."))  # the section has no files
    if cached is not None:
        return {**cached, "cache": "hit"}
    bar = tqdm(total=len(PROPERTIES), desc="property tests", leave=False, unit="property")
    result = run_properties(BUDGETS[preset.name], DEFAULT_SEED,
                            progress=lambda _: bar.update())
    bar.close()
    outputs.store(key, result, [], Path("."))
    return {**result, "cache": "miss"}
