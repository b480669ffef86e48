"""The ``mua-nbv`` command line: one argparse tree, each subcommand a small module of ``bridge.cli``.

Each subcommand module defines ``HELP`` (one line), ``DESCRIPTION`` or ``description()``,
``add_arguments(parser)`` and ``run(args) -> int``, and imports heavy libraries only inside ``run``.
Only the subcommand being run is fully built, so a service never imports another command's libraries
(the estimator does not load the planner, no service loads the simulator). Errors and signals are
handled once, in ``bridge.cli.launcher``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import sys
from collections.abc import Sequence
from types import ModuleType

#: subcommand -> module under bridge.cli (kept in the order shown by --help)
COMMANDS: dict[str, str] = {
    "demo": "bridge.cli.demo",
    "estimator": "bridge.cli.estimator",
    "planner": "bridge.cli.planner",
    "sim": "bridge.cli.sim",
    "replay": "bridge.cli.replay",
    "record": "bridge.cli.record",
    "ros": "bridge.cli.ros",
    "experiment": "bridge.cli.experiment",
    "bench": "bridge.cli.bench",
    "certs": "bridge.cli.certs",
    "warmup": "bridge.cli.warmup",
}

_VERBOSE_HELP = "more logging (-v info and zenoh's own warnings and connection errors, -vv debug)"
_DEFAULT_SAID = re.compile(r"\(default[:\s]", re.IGNORECASE)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Appends ``(default: X)`` once: not where the help already says its default, and not for a
    default that means "unset" (None, False, an empty list, a count) — those say what happens in words."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        unset = action.default in (None, False, argparse.SUPPRESS) or action.default in ([], ())
        if _DEFAULT_SAID.search(text) or unset:
            return text
        if isinstance(action, argparse._CountAction | argparse._VersionAction | argparse._HelpAction):
            return text
        return str(super()._get_help_string(action))


def version() -> str:
    """The installed package's version (``unknown`` in a source tree that was never installed)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version("mua-nbv")
    except PackageNotFoundError:
        return "unknown"


def _load(module_name: str) -> ModuleType | None:
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name != module_name:
            raise
        return None


def _selected(argv: Sequence[str] | None) -> set[str] | None:
    """The commands to build in full: the first command name in ``argv`` (None: all of them)."""
    if argv is None:
        return None
    for token in argv:
        if token in COMMANDS:
            return {token}
        if not token.startswith("-"):
            break
    return set()


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The whole tree (``argv`` None), or the tree with only ``argv``'s command built in full."""
    parser = argparse.ArgumentParser(
        prog="mua-nbv",
        allow_abbrev=False,
        description=(
            "Motion-uncertainty-aware next-best-view planning for reconstructing a moving object. "
            "Services talk over Eclipse Zenoh; experiments run in pybullet."
        ),
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help=_VERBOSE_HELP)
    parser.add_argument("--version", action="version", version=f"mua-nbv {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    full = _selected(argv)
    for name, module_name in COMMANDS.items():
        module = _load(module_name)
        if module is None:
            continue
        build = full is None or name in full
        description = module.HELP
        if build:
            description = module.description() if hasattr(module, "description") else module.DESCRIPTION
        p = sub.add_parser(
            name,
            help=module.HELP,
            description=description,
            allow_abbrev=False,
            formatter_class=HelpFormatter,
        )
        # -v after the command too; counted apart and added to the top-level count
        p.add_argument("-v", "--verbose", dest="verbose_sub", action="count", default=0, help=_VERBOSE_HELP)
        if build:
            module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def parse_args(argv: Sequence[str]) -> tuple[argparse.ArgumentParser, argparse.Namespace]:
    """The parser and the parsed ``argv``; ``verbose`` counts ``-v`` before and after the command."""
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    args.verbose = args.verbose + getattr(args, "verbose_sub", 0)
    return parser, args


def main(argv: list[str] | None = None) -> int:
    from bridge.cli.launcher import run_command

    parser, args = parse_args(sys.argv[1:] if argv is None else argv)
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    from bridge.net.zenoh_log import set_verbosity

    set_verbosity(args.verbose)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    return run_command(args.command, args._run, args)


if __name__ == "__main__":
    sys.exit(main())
