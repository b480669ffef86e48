"""Every ``mua-nbv bench`` target and the benchmark scripts, out of the core packages.

Each target module has ``run(quick: bool) -> dict`` with ``rows`` of p50/p99 per stage (the CLI in
``bridge.cli.bench`` prints them with the machine they ran on). The scripts (``merge_results``,
``render_tables``, ``fusion_agreement``) run as ``python -m mua_bench.<name>``. Speed is measured
here, never asserted in tests. This package may import every other one; none imports it.
"""
