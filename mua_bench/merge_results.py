"""Merge the results.json of experiments run in parts (e.g. one setting per machine) into one report.

``.venv/bin/python -m mua_bench.merge_results --preset depth-registration OUT PART [PART ...]``

Each PART is a report folder of the same preset, object and trajectory, run with a narrowed
``[experiment]`` grid (``--config``). Episodes depend on their (setting, method, seed) only, so the
merged runs are exactly those one invocation of the whole grid gives; they are renumbered in that
invocation's order (setting, then method, then seed), and the summary, the paired comparisons,
table.md, the plots and the PLYs are written again. Parts of another schema version are refused.

``--fill-config-defaults``: a part run before a config key existed gets that key at the code's
default in its run configs (listed in the report's notes). Use it only when that default leaves the
part's episodes unchanged, and check it: re-run a few of its episodes at the current code and
compare.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

from sim import tables
from sim.presets import PRESETS
from sim.report import table_document, write_plots
from sim.settings import SCHEMA_VERSION, SHAPE_SCHEMA_VERSION, SystemConfig, system_config_to_dict


def _fill(cfg: dict[str, Any], defaults: dict[str, Any], prefix: str = "") -> list[str]:
    """Add the keys of ``defaults`` missing from ``cfg`` (in place); returns their dotted names."""
    filled = []
    for k, v in defaults.items():
        if k not in cfg:
            cfg[k] = v
            filled.append(prefix + k)
        elif isinstance(v, dict) and isinstance(cfg[k], dict):
            filled += _fill(cfg[k], v, f"{prefix}{k}.")
    return filled


def merge(preset: str, parts: list[Path], fill_defaults: bool = False) -> dict[str, Any]:
    exp = PRESETS[preset].describe()
    docs = [json.loads((p / "results.json").read_text()) for p in parts]
    for p, d in zip(parts, docs, strict=True):
        if d["schema_version"] != SCHEMA_VERSION:
            lacks = " (it predates the shape metrics: no F-score or Chamfer; rerun it)"
            raise SystemExit(
                f"{p}: schema {d['schema_version']}, expected {SCHEMA_VERSION}"
                + (lacks if d["schema_version"] < SHAPE_SCHEMA_VERSION else "")
            )
    settings = [s["label"] for s in exp["settings"]]
    runs = [r for d in docs for r in d["runs"]]
    present = list(dict.fromkeys(r["method"] for r in runs))
    methods = [m for m in exp["methods"] if m in present] + [m for m in present if m not in exp["methods"]]
    seen = {(r["setting"], r["method"], r["seed"]) for r in runs}
    if len(seen) != len(runs):
        raise SystemExit("the parts overlap: a (setting, method, seed) appears twice")
    unknown = {r["setting"] for r in runs} - set(settings)
    if unknown:
        raise SystemExit(f"settings not in preset {preset}: {sorted(unknown)}")
    if fill_defaults:
        defaults = system_config_to_dict(SystemConfig())
        filled = sorted({k for r in runs for k in _fill(r["config"], defaults)})
        for d in docs:
            filled = sorted(set(filled) | set(_fill(d["config"], defaults)))
        if filled:
            exp["notes"] = [
                *exp["notes"],
                f"Keys filled at their defaults in parts run before they existed: {', '.join(filled)}.",
            ]
    runs.sort(key=lambda r: (settings.index(r["setting"]), methods.index(r["method"]), r["seed"]))
    for i, r in enumerate(runs):
        r["run"], r["episode_id"] = i, f"run-{i}"
    exp["methods"] = methods
    exp["seeds"] = max(r["seed"] for r in runs) + 1
    return {
        "schema_version": SCHEMA_VERSION,
        "experiment": exp,
        "config": docs[0]["config"],
        "runs": runs,
        "failed": [f for d in docs for f in d.get("failed", [])],
        "summary": tables.to_records(tables.summary_rows(runs)),
        "paired": tables.to_records(tables.paired_rows(runs)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", required=True, choices=sorted(PRESETS))
    ap.add_argument("out", type=Path)
    ap.add_argument("parts", type=Path, nargs="+")
    ap.add_argument("--fill-config-defaults", action="store_true", help="see the module docstring")
    args = ap.parse_args(argv)
    doc = merge(args.preset, args.parts, args.fill_config_defaults)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    for part in args.parts:
        for ply in part.glob("*.ply"):
            shutil.copy2(ply, out / ply.name)
        if (part / "config.toml").exists() and not (out / "config.toml").exists():
            shutil.copy2(part / "config.toml", out / "config.toml")
    (out / "results.json").write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    (out / "table.md").write_text(table_document(doc["runs"], doc["failed"], doc["experiment"]))
    write_plots(doc["runs"], out)
    print(f"wrote {out}: {len(doc['runs'])} runs from {len(args.parts)} parts")
    return 0


if __name__ == "__main__":
    sys.exit(main())
