"""`anklec export SPEC --format lsdyna|calculix [--protocol NAME] -o DECK`: write an LS-DYNA or CalculiX deck."""
from __future__ import annotations

import sys
from pathlib import Path


def add_arguments(p) -> None:
    p.add_argument("spec", help="the .ankle file (or a compiled model .json)")
    p.add_argument("--format", choices=["lsdyna", "calculix"], default="lsdyna",
                   help="deck format: lsdyna (keyword .k) or calculix (ccx .inp)")
    from anklelang.cli import GivenOnce

    p.add_argument("--protocol", action=GivenOnce, why="a deck holds one protocol; export once per protocol",
                   help="protocol to export (default: the model's first protocol)")
    p.add_argument("-o", "--output", required=True, help="the deck to write (e.g. deck.k, deck.inp)")
    p.add_argument("--friction-side", choices=["both", "steadier"], default=None,
                   help="(calculix) which side of a two-layer cartilage contact carries the friction: both "
                        "(default, each at mu) or steadier (the side whose master bone is nearer the ground, at "
                        "2 mu): ccx measures slip in a turned master's reference frame (docs/lsdyna.md)")


def run(args) -> int:
    from anklelang.cli import UserError, check_output_file

    check_output_file(args.output, example="deck.inp" if args.format == "calculix" else "deck.k")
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
    if args.friction_side and args.format != "calculix":
        raise UserError("--friction-side is an option of the CalculiX deck; add --format calculix or leave it out")
    _warn_suffix(out, args.format)
    if args.format == "calculix":
        from backends.calculix.deck import export_deck as export_inp

        info = export_inp(model, protocol, out, friction_side=args.friction_side or "both")
        summary = (f"{len(info.steps)} steps, {info.n_nodes} nodes, {info.n_wedges} rigid elements "
                   f"(cartilage, contact shells and bony-contact patches), {info.n_springs} fiber springs, "
                   f"{info.n_contact_pairs} contact pairs; run it with `ccx -i {out.with_suffix('').name}`")
    else:
        from backends.lsdyna.export import export_deck

        info = export_deck(model, protocol, out)
        summary = (f"{info.end_time:g} s, {info.n_nodes} nodes, {info.n_shells} bone shells, "
                   f"{info.n_solids} cartilage solids, {info.n_discrete} fiber springs")
    for w in info.warnings:  # ir_audit's are located already ('FILE:LINE:COL: warning: ...'): one 'warning:' each
        print(w if ": warning: " in w or w.startswith("warning: ") else f"anklec: warning: {w}", file=sys.stderr)
    print(f"wrote {out}: protocol {protocol}, {summary}", file=sys.stderr)
    return 0


_SUFFIXES = {"lsdyna": (".k", ".key", ".dyn"), "calculix": (".inp",)}
_NAMES = {"lsdyna": "an LS-DYNA keyword deck", "calculix": "a CalculiX deck"}


def _warn_suffix(out: Path, fmt: str) -> None:
    """-o deck.inp with --format lsdyna (the default) writes a deck its extension misnames: say so."""
    other = next((f for f, sufs in _SUFFIXES.items() if f != fmt and out.suffix.lower() in sufs), None)
    if other is not None:
        print(f"anklec: warning: -o {out}: '{out.suffix}' is the extension of {_NAMES[other]}, but this writes "
              f"{_NAMES[fmt]} (--format {fmt}); give --format {other} for {_NAMES[other]}", file=sys.stderr)


def _load_model(spec: str):
    from anklelang.cli import UserError

    path = Path(spec)
    if path.is_dir():
        raise UserError(f"{spec} is a directory; give a .ankle spec or a compiled model .json")
    if not path.is_file():
        raise UserError(f"no such file: {spec}; give a .ankle spec or a compiled model .json")
    if path.suffix == ".json":
        from anklelang.model import Model

        try:
            return Model.model_validate_json(path.read_bytes())
        except ValueError as exc:
            raise UserError(f"{spec} is not a compiled anklelang model ({_first_error(exc)}); "
                            "write one with `anklec compile SPEC -o model.json`") from None
    from anklelang.compiler import check_file
    from anklelang.errors import SpecError

    model, diags = check_file(path)
    if model is None:
        raise SpecError(diags)
    for d in diags:
        print(d.render(), file=sys.stderr)
    return model


def _first_error(exc: ValueError) -> str:
    """One line from a pydantic ValidationError (its text spans many lines)."""
    errors = getattr(exc, "errors", None)
    if callable(errors):
        try:
            errs = errors()
        except Exception:  # noqa: BLE001 - a message is all we want
            errs = []
        if errs:
            e = errs[0]
            loc = ".".join(str(x) for x in e.get("loc", ())) or "model"
            more = f" (+{len(errs) - 1} more)" if len(errs) > 1 else ""
            return f"{loc}: {e.get('msg', 'invalid')}{more}"
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
