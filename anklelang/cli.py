"""`anklec`: the command-line entry point.

Each subcommand lives in `anklelang/commands/<name>.py` and exposes
`add_arguments(parser)` and `run(args) -> int`.  This module only dispatches,
so a slow import (dartpy, matplotlib) is paid only by the command that needs it.

User mistakes surface as `SpecError`/`UserError` (exit 1, a clear message);
anything else is a bug: it is reported as an internal error, with the
traceback only under `--debug`.
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = {
    "check": "check one or more specs and report errors, warnings, joint gaps",
    "compile": "compile a spec to the JSON model (IR)",
    "fmt": "print a spec back out in canonical form",
    "run": "simulate protocols with the DART backend and write results/figures",
    "export": "export an LS-DYNA keyword deck",
    "check-deck": "check an LS-DYNA keyword deck (strict parse + reference checks)",
    "study": "run a study block (sensitivity, optimization, evaluation)",
    "diagnose": "locate a mismatch with recordings and name the missing physics",
    "view": "write a self-contained HTML 3D viewer of a model and its results",
}


class UserError(Exception):
    """A mistake the user can fix (bad arguments, missing files); printed without traceback."""


def _module(name: str):
    return importlib.import_module(f"anklelang.commands.{name.replace('-', '_')}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="anklec", description="anklelang compiler and tools")
    p.add_argument("--debug", action="store_true", help="show Python tracebacks for internal errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        sp = sub.add_parser(name, help=help_text, description=help_text)
        sp.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show Python tracebacks for internal errors")
        try:
            mod = _module(name)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith("anklelang.commands"):
                sp.set_defaults(_missing=name)
                continue
            raise
        mod.add_arguments(sp)
        sp.set_defaults(_run=mod.run)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 1
    if getattr(args, "_missing", None):
        print(f"anklec: error: command '{args._missing}' is not available in this installation",
              file=sys.stderr)
        return 1
    from anklelang.errors import SpecError
    from anklelang.results import SimulationError

    try:
        return int(args._run(args) or 0)
    except SpecError as exc:
        print(exc.render(), file=sys.stderr)
        return 1
    except SimulationError as exc:
        print(f"anklec: error: simulation did not converge: {exc}", file=sys.stderr)
        return 2
    except UserError as exc:
        print(f"anklec: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("anklec: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug, not a user mistake
        if getattr(args, "debug", False):
            raise
        print(f"anklec: internal error: {type(exc).__name__}: {exc}\n"
              "(this is a bug in anklec; re-run with --debug for the traceback)", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
