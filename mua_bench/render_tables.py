"""Rewrite every ``table.md`` under a results folder from its ``results.json`` (no episode is re-run).

Use after a change to how tables are written: ``.venv/bin/python -m mua_bench.render_tables results``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from sim.report import table_document


def main(root: str) -> int:
    for path in sorted(Path(root).rglob("results.json")):
        doc = json.loads(path.read_text())
        text = table_document(doc["runs"], doc.get("failed", []), doc.get("experiment"))
        path.with_name("table.md").write_text(text)
        print(f"wrote {path.with_name('table.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "results"))
