"""`anklec diagnose SPEC --data RECORDINGS.csv [--holdout CASE,...] -o DIR`.

Locates the mismatch between the spec's simulations and the recordings, ranks
physical mechanisms the spec may lack, refits the best, and writes report.md,
report.html, figures, diagnosis.json and diagnosed.ankle into DIR.
Exit 0 whatever the verdict; 1 for a user mistake.
"""
from __future__ import annotations

import os
import sys

FAMILIES = ("restraint", "boundary", "force", "cartilage", "stiffness", "friction", "rate", "marker", "reference")
ALIASES = {"load": "force", "tendon": "force"}  # earlier family names: a load and a tendon are one force now



MAX_CONTACT_RESOLUTION_MM = 5.0  # a joint's contact patch is 10-20 mm across: coarser leaves a layer a sample or two


def _contact_resolution(text: str) -> float:
    """argparse type: a spacing > 0 and no coarser than a contact patch can be sampled at (500 mm merged each
    layer into one sample and the diagnosis ran on a contact that was not the spec's)."""
    import argparse

    from anklelang.cli import positive_float

    value = positive_float(text)
    if value > MAX_CONTACT_RESOLUTION_MM:
        raise argparse.ArgumentTypeError(f"{text} mm is coarser than a joint's contact patch can be sampled; "
                                         f"give at most {MAX_CONTACT_RESOLUTION_MM:g} mm (3 is a fast choice)")
    return value

def _step(text: str):
    """--step-deg: a positive number of degrees, or 'spec' for the spec's own steps."""
    from anklelang.cli import positive_float

    return "spec" if text.strip().lower() == "spec" else positive_float(text)


def _groups(spec: str, text: str) -> tuple[str, ...] | None:
    """--recalibrate GROUP,...: None for 'all', () for 'none'; a group no ligament of the spec has is an error
    (it would recalibrate nothing without a word)."""
    from anklelang.cli import UserError
    from anklelang.compiler import compile_file

    if text.strip().lower() == "all":
        return None
    groups = tuple(g.strip() for g in text.split(",") if g.strip() and g.strip().lower() != "none")
    have = sorted({lig.group for lig in compile_file(spec).ligaments if lig.group})
    bad = [g for g in groups if g not in have]
    if bad:
        raise UserError(f"--recalibrate: no ligament of {spec} is in group(s) {', '.join(bad)} "
                        f"(its groups: {', '.join(have) or 'none'}; or 'all', 'none')")
    return groups


def add_arguments(p) -> None:
    from anklelang.cli import positive_float

    p.add_argument("spec", metavar="SPEC", help="the .ankle model to diagnose")
    p.add_argument("--data", required=True, metavar="RECORDINGS.csv",
                   help="tidy recordings (case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit)")
    p.add_argument("--holdout", default=None, metavar="CASE,...",
                   help="cases kept out of every fit, used only to confirm (default: the last case when "
                        "there are three or more; 'none' for no hold-out)")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--step-deg", type=_step, default=None, metavar="DEG|spec",
                   help="static-driver step (deg) of rotate phases while searching; default: the spacing of "
                        "the recorded angles (at most 10), used only if the spec as given agrees there with its "
                        "own steps at every recorded point; 'spec': the spec's own steps")
    p.add_argument("--contact-resolution", type=_contact_resolution, default=None, metavar="MM",
                   help="merge contact samples at this spacing, at most "
                        f"{MAX_CONTACT_RESOLUTION_MM:g} mm (coarser = faster; default: the backend's)")
    p.add_argument("--recalibrate", default=None, metavar="GROUP,...|none",
                   help="ligament groups whose toe regions may be re-fitted alongside each mechanism "
                        "(default: the thesis's nine ankle ligaments)")
    p.add_argument("--workers", type=int, default=2, help="parallel processes (default 2)")
    p.add_argument("--refit", type=int, default=2,
                   help="refit this many best-screened mechanisms besides the best of every family (default 2)")
    p.add_argument("--sites", type=int, default=None,
                   help="restraint regions per bone pair (default: as many as cover each pair's anatomical "
                        "window, at most 4, plus the pair's ligament sites of the spec)")
    p.add_argument("--only", default=None, metavar="FAMILY,...",
                   help="restrict the library to these families: " + ", ".join(FAMILIES))


def run(args) -> int:
    from anklelang.cli import UserError
    from anklelang.data import RecordingError
    from anklelang.diagnose.pipeline import DiagnoseError, Options, run_diagnosis
    from anklelang.diagnose.report import write

    for path, what in ((args.spec, "spec file"), (args.data, "recordings file")):
        if os.path.isdir(path):
            raise UserError(f"{path} is a directory; give the {what} itself")
        if not os.path.isfile(path):
            raise UserError(f"{what} not found: {path}")
    for value, option, least in ((args.workers, "--workers", 1), (args.refit, "--refit", 0),
                                 (args.sites, "--sites", 1)):
        if value is not None and value < least:
            raise UserError(f"{option} must be an integer >= {least}, got {value}")
    from anklelang.cli import check_output_dir

    check_output_dir(args.out)
    from anklelang.compiler import compile_file_warned

    # a spec error now, at its file:line:col (the diagnosis then reads the model from the cache)
    for text in compile_file_warned(args.spec)[1]:
        print(f"anklec: warning: {text}", file=sys.stderr)
    holdout = None
    if args.holdout is not None:
        holdout = [] if args.holdout.strip().lower() == "none" else \
            [c.strip() for c in args.holdout.split(",") if c.strip()]
    families = None
    if args.only is not None and not args.only.strip(", "):
        raise UserError(f"--only needs one or more families ({', '.join(FAMILIES)}); leave it out for all of them")
    if args.only:
        families = [ALIASES.get(f.strip(), f.strip()) for f in args.only.split(",") if f.strip()]
        bad = [f for f in families if f not in FAMILIES]
        if bad:
            raise UserError(f"--only: unknown famil{'y' if len(bad) == 1 else 'ies'} {', '.join(bad)} "
                            f"(choose from {', '.join(FAMILIES)})")
    spec_steps = args.step_deg == "spec"
    step = None if spec_steps else args.step_deg
    groups = Options.recal_groups if args.recalibrate is None else _groups(args.spec, args.recalibrate)
    opts = Options(holdout=holdout, step_deg=step, spec_steps=spec_steps, n_refit=args.refit,
                   sites_per_pair=args.sites, families=families, workers=args.workers,
                   contact_resolution=args.contact_resolution, recal_groups=groups)

    from anklelang.kernel_cache import warm
    from anklelang.progress import Stages

    warm()  # cold numba cache: compile once here (said so), before the workers fork
    try:
        with Stages() as progress:  # a bar per stage (screening, refits) on a terminal; silent in a log
            d = run_diagnosis(args.spec, args.data, args.out, opts, progress=progress)
    except (DiagnoseError, RecordingError) as exc:
        raise UserError(str(exc)) from None
    js = write(d, args.out)
    print(f"verdict: {js['verdict']}" + (f" — {js['mechanism']}" if js["mechanism"] else ""))
    if js.get("verdict_note"):
        print("but: " + js["verdict_note"])
    print(js["location"]["before"])
    r = js["rms"]
    print(f"normalised RMS fitted {r['fitted']['before']} -> {r['fitted']['after']}; "
          f"held-out {r['heldout']['before']} -> {r['heldout']['after']} "
          f"(recalibration only: {r['recalibration_only']['fitted']} / {r['recalibration_only']['heldout']})")
    print(f"wrote {os.path.join(args.out, 'report.md')}, diagnosis.json, diagnosed.ankle")
    return 0
