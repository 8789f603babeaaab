"""`anklec check-deck DECK.k`: strict parse + reference checks; exit 1 if any problem."""
from __future__ import annotations

import sys
from pathlib import Path


def add_arguments(p) -> None:
    p.add_argument("deck", help="the LS-DYNA keyword file (.k)")


def run(args) -> int:
    from anklelang.cli import UserError
    from backends.lsdyna.check import check_deck

    path = Path(args.deck)
    if path.is_dir():
        raise UserError(f"{args.deck} is a directory; give the keyword file (.k) that `anklec export` wrote")
    if not path.is_file():
        raise UserError(f"no such file: {args.deck}; write a deck with `anklec export SPEC -o {args.deck}`")
    data = path.read_bytes()
    if b"\0" in data[:65536]:
        raise UserError(f"{args.deck} is a binary file, not an LS-DYNA keyword deck (text starting with *KEYWORD)")
    problems = check_deck(path)
    for p in problems:
        print(p.render(str(path)), file=sys.stderr)
    if problems:
        print(f"{len(problems)} problem{'s' if len(problems) != 1 else ''} in {path}", file=sys.stderr)
        return 1
    print(f"{path}: ok (strict parse, references, round trip)", file=sys.stderr)
    return 0

