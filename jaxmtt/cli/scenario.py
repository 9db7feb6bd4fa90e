"""``jaxmtt scenario {check, list, show}``: validate, list and print scenarios (no JAX)."""

from __future__ import annotations

import argparse
import os
import sys
import warnings

from jaxmtt.cli.common import EXIT_INVALID, HelpFormatter, examples
from jaxmtt.config import ScenarioError, ScenarioWarning
from jaxmtt.experiments.storage import dumps_json


def _scenario_check(args: argparse.Namespace) -> int:
    from jaxmtt.config.toml_io import load_scenario, scenario_to_toml

    status = 0
    for i, src in enumerate(args.sources):
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", ScenarioWarning)
                sc = load_scenario(src)
        except ScenarioError as exc:
            print(f"error: {exc}", file=sys.stderr)
            status = EXIT_INVALID
            continue
        flagged = [w for w in caught if issubclass(w.category, ScenarioWarning)]
        for w in caught:
            if w not in flagged:
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        for w in flagged:
            kind = "error" if args.strict else "warning"
            print(f"{kind}: {w.message}" + (" (--strict)" if args.strict else ""), file=sys.stderr)
        if args.strict and flagged:
            status = EXIT_INVALID
            continue
        digest = sc.config_hash()
        if args.format == "json":
            doc = {"source": src, "config_hash": digest, "scenario": sc.to_dict(resolved=True)}
            print(dumps_json(doc, indent=2))
        else:
            if i:
                print()
            header = (
                f"scenario {sc.name!r} from {src}: valid\n"
                f"{sc.n_agents} agents, {sc.num_targets} targets, {sc.sim.epochs} epochs of "
                f"{sc.sim.period!r} s\nconfig_hash: {digest}"
            )
            sys.stdout.write(scenario_to_toml(sc, header=header, annotate=True))
            print(f"# config_hash: {digest}")
    return status


def _scenario_list(args: argparse.Namespace) -> int:
    from jaxmtt.config.builtin_scenarios import builtin_description, list_builtins

    names = list_builtins()
    width = max(len(n) for n in names)
    for n in names:
        print(f"{n:<{width}}  {builtin_description(n)}")
    return 0


def _scenario_show(args: argparse.Namespace) -> int:
    from jaxmtt.config.builtin_scenarios import list_builtins
    from jaxmtt.config.toml_io import load_scenario, scenario_to_toml

    sc = load_scenario(args.name)
    is_file = os.path.isfile(args.name) or args.name not in list_builtins()
    what = f"scenario from {args.name}:" if is_file else "built-in scenario"
    header = (
        f"{what} {sc.name!r} as a complete jaxmtt scenario file\n"
        f"config_hash: {sc.config_hash()}\n"
        "Load it with `jaxmtt scenario check FILE`; format: docs/scenario.md"
    )
    sys.stdout.write(scenario_to_toml(sc, header=header))
    return 0


def add_scenario_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``jaxmtt scenario {check,list,show}``."""
    p = subparsers.add_parser(
        "scenario",
        help="validate, list and print scenarios",
        description="Validate, list and print scenario configurations (no JAX needed).",
        formatter_class=HelpFormatter,
        epilog=examples(
            "jaxmtt scenario list",
            "jaxmtt scenario show parking > my.toml         # edit, then:",
            "jaxmtt scenario check my.toml",
        ),
    )
    sub = p.add_subparsers(dest="scenario_command", metavar="ACTION", required=True)

    c = sub.add_parser(
        "check",
        help="validate scenario files or built-in names and print the resolved configuration",
        description="Validate each scenario (TOML file or built-in name) and print its resolved "
        "configuration and config hash. Exit status 2 if any is invalid. Settings that are "
        "valid but ignored or probably unintended (an unused truth_seed, belief_tracks below "
        "the number of targets, no UAV able to reach any target, ...) print `warning:` lines "
        "and exit 0, or are errors with --strict.",
        formatter_class=HelpFormatter,
        epilog=examples(
            "jaxmtt scenario check parking",
            "jaxmtt scenario check my.toml --strict        # warnings are errors (CI)",
            "jaxmtt scenario check my.toml --format json | jq .config_hash",
        ),
    )
    c.add_argument(
        "sources",
        nargs="+",
        metavar="FILE_OR_NAME",
        help="a scenario TOML file or a built-in scenario name (see `jaxmtt scenario list`)",
    )
    c.add_argument(
        "--strict",
        action="store_true",
        help="treat warnings (settings that are valid but probably unintended, or ignored) as "
        "errors: exit status 2",
    )
    c.add_argument(
        "--format",
        choices=("toml", "json"),
        default="toml",
        help="output format: annotated TOML (default) or JSON with the resolved values",
    )
    c.set_defaults(handler=_scenario_check)

    ls = sub.add_parser(
        "list",
        help="list the built-in scenarios",
        description="List the built-in scenarios.",
        formatter_class=HelpFormatter,
        epilog=examples("jaxmtt scenario list"),
    )
    ls.set_defaults(handler=_scenario_list)

    s = sub.add_parser(
        "show",
        help="print a scenario as a complete TOML file",
        description="Print a built-in scenario (or a scenario file, with its base merged in) as a "
        "complete TOML file that `jaxmtt scenario check` reads back to the same configuration.",
        formatter_class=HelpFormatter,
        epilog=examples(
            "jaxmtt scenario show parking > my.toml",
            "jaxmtt scenario show my.toml                 # a file, with its base merged in",
        ),
    )
    s.add_argument("name", metavar="NAME", help="a built-in scenario name, or a scenario TOML file")
    s.set_defaults(handler=_scenario_show)
