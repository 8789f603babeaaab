"""`anklec compile SPEC [-o model.json]`: compile a spec to the JSON IR."""
from __future__ import annotations

import sys


def add_arguments(p) -> None:
    p.add_argument("spec", help="the .ankle file")
    p.add_argument("-o", "--output", help="write the model JSON here (default: stdout)")


def run(args) -> int:
    from anklelang.compiler import check_file
    from anklelang.errors import SpecError

    if args.output is not None:
        from anklelang.cli import check_output_file

        check_output_file(args.output, example="model.json")
    model, diags = check_file(args.spec)
    if model is None:
        raise SpecError(diags)
    for d in diags:
        print(d.render(), file=sys.stderr)
    text = model.to_json()
    if args.output:
        with open(args.output, "w", encoding="utf-8") as fh:
            fh.write(text)
        print(f"wrote {args.output}: {len(model.bones)} bones, {len(model.ligaments)} ligaments, "
              f"{len(model.iom)} IOM, {len(model.cartilage)} cartilage layers, {len(model.protocols)} protocols",
              file=sys.stderr)
    else:
        sys.stdout.write(text + "\n")
    return 0
