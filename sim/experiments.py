"""Experiments as grids of runs, and a runner that spreads the runs over processes.

An experiment is a grid: settings (the independent variable, as config overrides) × methods (planner
overrides) × seeds. Config layers, later wins: defaults → the preset's ``base`` → a user TOML file →
command-line flags → the setting's overrides → the method's overrides. All methods of one seed share
the trajectory and the measurement realisations (``sim.episode``).

The paper's presets are in ``sim.presets``; one run (its spec, its failure record, the work
function) is ``sim.runs``. Runs go to an executor (``sim.executors``: a ``spawn`` process pool, or a
Dask cluster); each worker builds its own world and reads the ground truth from the disk cache that
the parent fills first (or renders it, on a host without that cache). Results come back in run order
whatever the executor or the worker count, so the output is reproducible.
As with any ``spawn`` pool, a script that calls ``run_experiment`` must guard its entry point with
``if __name__ == "__main__":`` (the ``mua-nbv`` command does).
"""

from __future__ import annotations

import dataclasses
import logging
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from mua_config import ConfigFileError
from planner.policies import POLICIES
from sim.errors import SimConfigError
from sim.runs import RunSpec
from sim.settings import SystemConfig, system_config_from_mapping, system_config_to_dict

log = logging.getLogger(__name__)


def _method_names() -> tuple[str, ...]:
    names: list[str] = []
    for spec in POLICIES.values():
        names += [spec.name, f"{spec.name}N (e.g. {spec.name}10)"] if spec.sample_suffix else [spec.name]
    return tuple(names)


#: Method names an experiment accepts: every planner policy, and NAME<N> (N samples) where it applies.
METHOD_NAMES = (*_method_names(), "any of them + -vis")
#: a method name ending in this scores only the frontier some candidate can see (planner.visibility)
VISIBLE_SUFFIX = "-vis"


def method_overrides(name: str) -> dict[str, Any]:
    """Planner overrides of a method name: a policy name (``planner.policy_names()``), or e.g. mc10 /
    mc20 / mc40 (N samples) for a policy that draws samples; ``NAME-vis`` is NAME with
    ``visible_frontier_only = True``."""
    if name.endswith(VISIBLE_SUFFIX) and len(name) > len(VISIBLE_SUFFIX):
        return {**method_overrides(name[: -len(VISIBLE_SUFFIX)]), "visible_frontier_only": True}
    if name in POLICIES:
        return {"policy": name}
    match = re.fullmatch(r"([a-z]+)(\d+)", name)
    if match and match.group(1) in POLICIES and POLICIES[match.group(1)].sample_suffix:
        return {"policy": match.group(1), "n_samples": int(match.group(2))}
    raise SimConfigError(f"unknown method {name!r} (known: {', '.join(METHOD_NAMES)})")


@dataclass(frozen=True)
class Setting:
    """One value of an experiment's independent variable: a label and nested config overrides."""

    label: str
    overrides: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ExperimentConfig:
    """A preset: what varies (settings), which methods, how many seeds, and the common base."""

    name: str
    description: str
    methods: tuple[str, ...]
    settings: tuple[Setting, ...]
    seeds: int = 10
    base: Mapping[str, Any] = field(default_factory=dict)
    #: paper figures to print next to ours: {setting label: {method: (mean, std)}} (final completeness)
    paper: Mapping[str, Mapping[str, tuple[float, float]]] = field(default_factory=dict)
    #: caveats printed under the table
    notes: tuple[str, ...] = ()

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "methods": list(self.methods),
            "settings": [{"label": s.label, "overrides": dict(s.overrides)} for s in self.settings],
            "seeds": self.seeds,
            "base": dict(self.base),
            "paper": {k: {m: list(v) for m, v in d.items()} for k, d in self.paper.items()},
            "notes": list(self.notes),
        }


def merge(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    """``a`` with ``b`` merged in, recursively for nested tables (``b`` wins)."""
    return _merge(a, b)


def _merge(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def customize(exp: ExperimentConfig, table: Mapping[str, Any]) -> ExperimentConfig:
    """``exp`` with a TOML ``[experiment]`` table applied: ``methods`` (list), ``seeds`` (int),
    ``description`` (str) and ``settings`` (array of tables ``{label, overrides}``) replace the preset's.

    Example::

        [experiment]
        methods = ["mc40", "tracking"]
        seeds = 5
        [[experiment.settings]]
        label = "duck"
        overrides = { sim = { target = "duck" } }
    """
    known = {"methods", "seeds", "description", "settings"}
    for key in table:
        if key not in known:
            raise ConfigFileError(f"experiment.{key}: unknown key (known: {', '.join(sorted(known))})")
    changes: dict[str, Any] = {"name": f"{exp.name}+custom", "paper": {}}
    if "methods" in table:
        methods = table["methods"]
        if not isinstance(methods, list) or not methods or not all(isinstance(m, str) for m in methods):
            raise ConfigFileError(f"experiment.methods: expected a non-empty list of names, got {methods!r}")
        for m in methods:
            method_overrides(m)
        changes["methods"] = tuple(methods)
    if "seeds" in table:
        seeds = table["seeds"]
        if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
            raise ConfigFileError(f"experiment.seeds: expected an integer >= 1, got {seeds!r}")
        changes["seeds"] = seeds
    if "description" in table:
        changes["description"] = str(table["description"])
    if "settings" in table:
        items = table["settings"]
        if not isinstance(items, list) or not items:
            raise ConfigFileError("experiment.settings: expected a non-empty array of tables")
        settings = []
        for i, item in enumerate(items):
            where = f"experiment.settings[{i}]"
            if (
                not isinstance(item, Mapping)
                or not isinstance(item.get("label"), str)
                or set(item) - {"label", "overrides"}
            ):
                raise ConfigFileError(
                    f"{where}: expected a table with 'label' (string) and optional 'overrides'"
                )
            overrides = item.get("overrides", {})
            if not isinstance(overrides, Mapping):
                raise ConfigFileError(f"{where}.overrides: expected a table")
            settings.append(Setting(item["label"], dict(overrides)))
        changes["settings"] = tuple(settings)
    return dataclasses.replace(exp, **changes)


def base_config(exp: ExperimentConfig, user: Mapping[str, Any] | None = None) -> SystemConfig:
    """Defaults → preset base → ``user`` overrides (config file + flags, already merged)."""
    return system_config_from_mapping(_merge(exp.base, user or {}))


def plan_runs(
    exp: ExperimentConfig,
    base: SystemConfig,
    *,
    seeds: int | None = None,
    methods: Sequence[str] | None = None,
) -> list[RunSpec]:
    """Every (setting, method, seed) of ``exp`` over ``base``, each config validated up front."""
    n_seeds = exp.seeds if seeds is None else seeds
    if n_seeds < 1:
        raise SimConfigError(f"seeds: must be >= 1, got {n_seeds}")
    chosen = tuple(methods) if methods else exp.methods
    base_data = system_config_to_dict(base)
    runs: list[RunSpec] = []
    for setting in exp.settings:
        for method in chosen:
            data = _merge(_merge(base_data, setting.overrides), {"planner": method_overrides(method)})
            team = _team_table(data.pop("team", None), setting.label)  # a team of robots: not a system table
            cfg = system_config_from_mapping(data)  # parsed once: a bad one fails before any process starts
            for seed in range(n_seeds):
                runs.append(RunSpec(len(runs), setting.label, method, seed, data, cfg, team))
    return runs


def _team_table(table: Any, label: str) -> dict[str, Any] | None:
    """A setting's ``team`` table (``sim.team_episode.TeamConfig`` fields), checked; None: one robot."""
    if table is None:
        return None
    from sim.team_episode import team_from_table

    team_from_table(dict(table) if isinstance(table, Mapping) else table, f"setting {label!r}: team")
    return dict(table)


def prepare_ground_truth(runs: Sequence[RunSpec]) -> None:
    """Render and cache each distinct ground truth once, before the workers need it."""
    from sim.episode import make_scene

    seen = set()
    for spec in runs:
        cfg = spec.system_config()
        key = (cfg.sim, cfg.camera)
        if key not in seen:
            seen.add(key)
            try:
                make_scene(cfg).close()
            except Exception as exc:  # the runs that need this scene fail one by one, with this reason
                log.error("cannot prepare the scene of %s: %s", cfg.sim.target, exc)


def run_experiment(
    runs: Sequence[RunSpec],
    *,
    workers: int = 2,
    progress: bool = True,
    executor: str = "local",
    scheduler: str | None = None,
) -> list[Any]:
    """Run ``runs`` with ``executor`` (``local``: ``workers`` spawned processes, 1 = in this process;
    ``dask``: on the cluster at ``scheduler``, or on a LocalCluster of ``workers`` processes); results in
    run order, each an ``EpisodeResult`` or a ``FailedRun`` (see ``sim.executors``)."""
    from tqdm import tqdm

    from sim.executors import ExecutorConfig, execute, in_run_order

    config = ExecutorConfig(executor, scheduler, workers)
    prepare_ground_truth(runs)
    bar = tqdm(total=len(runs), unit="run", disable=not progress, dynamic_ncols=True)

    def tick(spec: RunSpec) -> None:
        bar.set_postfix_str(f"{spec.method} {spec.setting}", refresh=False)
        bar.update(1)

    try:
        results = execute(runs, config, tick=tick)
    finally:
        bar.close()
    return in_run_order(runs, results)
