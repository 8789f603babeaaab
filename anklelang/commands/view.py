"""`anklec view SPEC [--protocol NAME --results DIR] -o model.html`."""
from __future__ import annotations

from pathlib import Path

from anklelang.cli import UserError


def add_arguments(p):
    p.add_argument("spec", type=Path)
    p.add_argument("--protocol", help="protocol whose steps to animate (needs --results)")
    p.add_argument("--results", type=Path, help="output folder of `anklec run`")
    p.add_argument("-o", "--output", type=Path, default=Path("model.html"))


def run(args) -> int:
    from anklelang.compiler import compile_file
    from anklelang.viewer import write_viewer

    if bool(args.protocol) != bool(args.results):
        raise UserError("--protocol and --results go together (animate a protocol from a run's results)")
    model = compile_file(args.spec)
    if args.protocol:
        try:
            model.protocol(args.protocol)
        except KeyError:
            names = ", ".join(p.name for p in model.protocols)
            raise UserError(f"{args.spec}: no protocol named {args.protocol!r} (protocols: {names})")
    try:
        out = write_viewer(model, args.output, args.protocol, args.results)
    except (FileNotFoundError, ValueError) as exc:
        raise UserError(str(exc))
    print(f"wrote {out}")
    return 0
