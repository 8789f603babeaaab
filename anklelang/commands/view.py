"""`anklec view SPEC [--protocol NAME --results DIR] -o model.html`."""
from __future__ import annotations

import csv
import sys
from pathlib import Path

from anklelang.cli import UserError

# the kinematics.csv columns the viewer reads (anklelang.results.KINEMATICS_COLUMNS)
_NEEDED = ("protocol", "step", "input_deg", "bone", "yaw_deg", "pitch_deg", "roll_deg", "dx_mm", "dy_mm", "dz_mm")


def add_arguments(p):
    p.add_argument("spec", type=Path)
    from anklelang.cli import GivenOnce

    p.add_argument("--protocol", action=GivenOnce, why="the viewer animates one protocol",
                   help="protocol whose steps to animate (needs --results)")
    p.add_argument("--results", type=Path, help="output folder of `anklec run`")
    p.add_argument("-o", "--output", type=Path, default=Path("model.html"))


def run(args) -> int:
    from anklelang.cli import check_output_file
    from anklelang.compiler import compile_file_warned
    from anklelang.viewer import write_viewer

    if bool(args.protocol) != bool(args.results):
        raise UserError("--protocol and --results go together (animate a protocol from a run's results)")
    check_output_file(args.output, create_parents=True, example="model.html")
    if Path(args.output).suffix.lower() not in (".html", ".htm"):
        print(f"anklec: warning: -o {args.output}: the viewer is an HTML page; name it .html so that a browser "
              "opens it", file=sys.stderr)
    if args.results is not None:
        _check_results(args.results, args.spec, args.protocol)
    model, warnings = compile_file_warned(args.spec)
    for text in warnings:
        print(f"anklec: warning: {text}", file=sys.stderr)
    if args.protocol:
        try:
            model.protocol(args.protocol)
        except KeyError:
            names = ", ".join(p.name for p in model.protocols)
            if not names:
                raise UserError(f"{args.spec}: the spec defines no protocol, so there is nothing to animate; "
                                "drop --protocol/--results to view the model at neutral") from None
            raise UserError(f"{args.spec}: no protocol named {args.protocol!r} (protocols: {names})") from None
    try:
        out = write_viewer(model, args.output, args.protocol, args.results)
    except ValueError as exc:
        if "no rows for protocol" in str(exc):
            raise UserError(f"{exc}; run it first: anklec run {args.spec} --protocol {args.protocol} "
                            f"-o {args.results}") from None
        raise UserError(f"{args.results / 'kinematics.csv'}: a value is not a number ({exc}); "
                        "re-run `anklec run` to rewrite it") from None
    except FileNotFoundError as exc:
        raise UserError(str(exc)) from None
    print(f"wrote {out}")
    return 0


def _check_results(results: Path, spec, protocol) -> None:
    """--results is the output folder of `anklec run` with a readable kinematics.csv."""
    if results.is_file():
        raise UserError(f"--results {results}: is a file; give the output folder of `anklec run` "
                        f"(the directory that holds kinematics.csv)")
    path = results / "kinematics.csv"
    if not path.is_file():
        raise UserError(f"--results {results}: no kinematics.csv there; run `anklec run {spec} "
                        f"--protocol {protocol} -o {results}` first")
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            header = next(csv.reader(fh), [])
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UserError(f"{path}: cannot read it ({exc}); re-run `anklec run` to rewrite it") from None
    missing = [c for c in _NEEDED if c not in header]
    if missing:
        raise UserError(f"{path}: not a kinematics table of `anklec run` (missing column(s) "
                        f"{', '.join(missing)}); re-run `anklec run {spec} --protocol {protocol} -o {results}`")
