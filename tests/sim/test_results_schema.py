"""results.json carries a schema_version that moves whenever its fields do.

``results_schema.json`` (beside this file) holds the field paths of every schema version. The fields
of a freshly written report must be exactly those of the current ``SCHEMA_VERSION``; a change of
fields without a new version (or a new version with the old fields) fails here. To change the
schema: bump ``sim.settings.SCHEMA_VERSION`` and add its field list (``python
tests/sim/test_results_schema.py OUT_DIR/results.json`` prints it).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from sim.experiments import base_config, plan_runs, run_experiment
from sim.presets import PRESETS
from sim.report import write_report
from sim.runs import FailedRun
from sim.settings import SCHEMA_VERSION

REGISTRY = Path(__file__).with_name("results_schema.json")
#: free-form tables whose keys are data (setting labels, overrides), not fields
FREE_FORM = ("overrides", "base", "paper")


def field_paths(doc: Any, prefix: str = "") -> set[str]:
    """Every key path of a JSON document (lists as ``[]``, free-form tables as one field)."""
    out: set[str] = set()
    if isinstance(doc, Mapping):
        for key, value in doc.items():
            path = f"{prefix}.{key}" if prefix else str(key)
            out.add(path)
            if key not in FREE_FORM:
                out |= field_paths(value, path)
    elif isinstance(doc, list):
        for item in doc:
            out |= field_paths(item, f"{prefix}[]")
    return out


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("schema")
    exp = PRESETS["smoke"]
    base = base_config(exp, {"sim": {"cache_dir": str(tmp / "cache")}, "episode": {"iterations": 1}})
    runs = plan_runs(exp, base, seeds=2)
    results = run_experiment(runs, workers=1, progress=False)
    failure = FailedRun(99, "default", "mc10", 7, "RuntimeError: x", "Traceback ...")
    write_report(tmp / "out", results, base, experiment=exp.describe(), failures=[failure])
    return json.loads((tmp / "out" / "results.json").read_text())  # type: ignore[no-any-return]


def test_fields_match_the_current_schema_version(written: dict[str, Any]) -> None:
    registry = json.loads(REGISTRY.read_text())
    assert written["schema_version"] == SCHEMA_VERSION
    assert str(SCHEMA_VERSION) in registry, f"add the fields of schema {SCHEMA_VERSION} to {REGISTRY.name}"
    expected = set(registry[str(SCHEMA_VERSION)])
    found = field_paths(written)
    assert found == expected, (
        f"results.json fields changed without a schema_version bump: added {sorted(found - expected)}, "
        f"removed {sorted(expected - found)}"
    )


def test_every_version_has_its_own_fields() -> None:
    registry = json.loads(REGISTRY.read_text())
    versions = sorted(int(v) for v in registry)
    assert versions[-1] == SCHEMA_VERSION, "the newest registered schema must be the current one"
    fields = [frozenset(registry[str(v)]) for v in versions]
    assert len(set(fields)) == len(fields), "two schema versions with the same fields"


if __name__ == "__main__":
    print(json.dumps(sorted(field_paths(json.loads(Path(sys.argv[1]).read_text()))), indent=1))
