"""`anklec export SPEC --format lsdyna [--protocol NAME] -o DECK.k`: write an LS-DYNA deck."""
from __future__ import annotations

import sys
from pathlib import Path


def add_arguments(p) -> None:
    p.add_argument("spec", help="the .ankle file (or a compiled model .json)")
    p.add_argument("--format", choices=["lsdyna"], default="lsdyna", help="deck format (lsdyna)")
    p.add_argument("--protocol", help="protocol to export (default: the model's first protocol)")
    p.add_argument("-o", "--output", required=True, help="the keyword deck to write (e.g. deck.k)")


def run(args) -> int:
    from anklelang.cli import UserError
    from backends.lsdyna.export import export_deck

    model = _load_model(args.spec)
    if not model.protocols:
        raise UserError(f"{args.spec}: the model has no protocol to export")
    names = [p.name for p in model.protocols]
    protocol = args.protocol or names[0]
    if protocol not in names:
        from anklelang.errors import did_you_mean

        hint = did_you_mean(protocol, names)
        raise UserError(f"no protocol named '{protocol}' in {args.spec} (has: {', '.join(names)})"
                        + (f"; {hint}" if hint else ""))
    out = Path(args.output)
    if not out.parent.is_dir():
        raise UserError(f"output directory {out.parent} does not exist")
    info = export_deck(model, protocol, out)
    for w in info.warnings:
        print(f"anklec: warning: {w}", file=sys.stderr)
    print(f"wrote {out}: protocol {protocol}, {info.end_time:g} s, {info.n_nodes} nodes, "
          f"{info.n_shells} bone shells, {info.n_solids} cartilage solids, "
          f"{info.n_discrete} fiber springs", file=sys.stderr)
    return 0


def _load_model(spec: str):
    from anklelang.cli import UserError

    path = Path(spec)
    if not path.is_file():
        raise UserError(f"no such file: {spec}")
    if path.suffix == ".json":
        from anklelang.model import Model

        try:
            return Model.model_validate_json(path.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise UserError(f"{spec} is not a compiled anklelang model: {exc}") from None
    from anklelang.compiler import check_file
    from anklelang.errors import SpecError

    model, diags = check_file(path)
    if model is None:
        raise SpecError(diags)
    for d in diags:
        print(d.render(), file=sys.stderr)
    return model
