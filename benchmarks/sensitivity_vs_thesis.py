"""Compare a finished sensitivity study with the thesis (Mane, UVA; section 3.2, Appendix 1, Table 6).

    .venv/bin/python benchmarks/sensitivity_vs_thesis.py out/sens1000_v2 [--markdown FILE]

Reads the study's own outputs (no regression is recomputed):

* `sensitivity.csv` — coefficient b, interval and p value of every (response, variable);
* `mr2.csv` — mR² per response;
* `samples.csv` — the responses per sample (for the response spread and the sample count).

and the thesis's numbers in `data/thesis_appendix1_top6.csv` (Appendix 1, the six most
significant variables per response, b as printed in the thesis's left-foot frame) and
`data/thesis_table6_mr2.csv` (Table 6).  The thesis's b are mirrored to our right foot: yaw and
pitch change sign, roll keeps it (docs/validation.md, "Sign mapping").

Writes the markdown tables of docs/validation.md "Sensitivity study vs thesis" (top 3 and sign
agreement, the 54 thesis top-6 coefficient pairs, Table 6, toe vs fiber-count share, response
spread) and a list of the summary numbers the prose quotes, to stdout or --markdown FILE.
Ranking is by p value, then |b| (as `Fit.top` and Appendix 1); `sensitivity.csv` stores p to 4
significant digits, so two p values equal to that precision are ranked by |b|.
"""
from __future__ import annotations

import argparse
import csv
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from anklelang.studies.labels import label  # noqa: E402

THESIS_TOP6 = ROOT / "data" / "thesis_appendix1_top6.csv"
THESIS_MR2 = ROOT / "data" / "thesis_table6_mr2.csv"


@dataclass(frozen=True)
class Coef:
    variable: str  # path, e.g. ligament.ATiF.toe
    b: float
    ci_low: float
    ci_high: float
    p: float
    significant: bool

    @property
    def label(self) -> str:
        return label(self.variable)

    @property
    def kind(self) -> str:
        return self.variable.rsplit(".", 1)[-1]  # toe | fibers | skewness


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(line for line in fh if not line.startswith("#")))


def mirror(response: str, b_left: float) -> float:
    """Thesis left-foot coefficient -> our right-foot frame: yaw and pitch flip, roll keeps its sign."""
    angle = response.rsplit(".", 1)[-1]
    if angle in ("yaw", "pitch"):
        return -b_left
    if angle == "roll":
        return b_left
    raise ValueError(f"no sign mapping for response {response!r}")


def load_study(folder: Path):
    coefs: dict[str, list[Coef]] = {}
    for r in _rows(folder / "sensitivity.csv"):
        coefs.setdefault(r["response"], []).append(
            Coef(r["variable"], float(r["coefficient"]), float(r["ci_low"]), float(r["ci_high"]),
                 float(r["p_value"]), r["significant"] == "yes"))
    mr2 = {r["response"]: float(r["mr2"]) for r in _rows(folder / "mr2.csv")}
    samples = _rows(folder / "samples.csv")
    return coefs, mr2, samples


def ranked(cs: list[Coef]) -> list[Coef]:
    return sorted(cs, key=lambda c: (c.p, -abs(c.b), c.variable))


def pfmt(p: float) -> str:
    return "0" if p == 0 else f"{p:.2g}"


def build(folder: Path) -> tuple[str, dict]:
    coefs, mr2, samples = load_study(folder)
    responses = list(coefs)
    thesis: dict[str, list[tuple[str, float]]] = {}
    rows = _rows(THESIS_TOP6)
    order = {r["response"]: k for k, r in reversed(list(enumerate(rows)))}  # file order of the responses
    for r in sorted(rows, key=lambda r: (order[r["response"]], int(r["rank"]))):
        thesis.setdefault(r["response"], []).append((r["variable"], float(r["b"])))
    thesis_mr2 = {r["response"]: float(r["mr2"]) for r in _rows(THESIS_MR2)}
    missing = [r for r in thesis if r not in coefs]
    if missing:
        raise SystemExit(f"{folder}: no coefficients for thesis response(s) {', '.join(missing)}")
    responses = [r for r in thesis]  # thesis order (fibula, talus, navicular; yaw, pitch, roll)
    ok = [s for s in samples if s["status"] == "ok"]
    failed = len(samples) - len(ok)
    idx = sorted(int(s["index"]) for s in samples)

    out: list[str] = []
    summary: dict = {"samples": len(samples), "ok": len(ok), "failed": failed,
                     "index_range": (idx[0], idx[-1]) if idx else None,
                     "contiguous": idx == list(range(len(idx)))}
    by_label = {r: {c.label: c for c in coefs[r]} for r in responses}
    rank_of = {r: {c.label: k + 1 for k, c in enumerate(ranked(coefs[r]))} for r in responses}

    # -- top 3 and sign agreement ------------------------------------------------------------
    out += ["| response | ours: top 3 (p-ranked), b in deg, right foot | thesis: top 3, b mirrored to right "
            "foot [as printed, left foot] | top-3 overlap | top-6 sign agreement (thesis's top 6) |",
            "|---|---|---|:---:|:---:|"]
    total = 0
    detail = []
    overlaps = {}
    first_agree = []
    disagree = []
    for r in responses:
        top = ranked(coefs[r])[:3]
        t6 = thesis[r]
        ticks = []
        for k, (v, bl) in enumerate(t6):
            ours = by_label[r][v]
            bm = mirror(r, bl)
            agree = (ours.b > 0) == (bm > 0) and ours.b != 0
            ticks.append("✓" if agree else "✗")
            total += agree
            if not agree:
                disagree.append((r, v, bm, ours))
            if k == 0:
                first_agree.append((r, v, bm, ours, agree, rank_of[r][v]))
            detail.append(f"| {r} | {v} | {bl:+.2f} | {bm:+.2f} | {ours.b:+.2f} | {pfmt(ours.p)} | "
                          f"{'*' if ours.significant else ''} | {'agree' if agree else 'OPPOSITE'} |")
        ov = len({c.label for c in top} & {v for v, _ in t6[:3]})
        overlaps[r] = ov
        ours_txt = ", ".join(f"{c.label} {c.b:+.2f}" for c in top)
        th_txt = ", ".join(f"{v} {mirror(r, bl):+.2f} [{bl:+.2f}]" for v, bl in t6[:3])
        out.append(f"| {r} | {ours_txt} | {th_txt} | {ov}/3 | {sum(t == '✓' for t in ticks)}/6 "
                   f"({' '.join(ticks)}) |")
    n_pairs = sum(len(t) for t in thesis.values())
    out += ["", f"Total sign agreement: {total}/{n_pairs}", "",
            "<details><summary>All 54 coefficient pairs (thesis's top 6 per response, with our b, p, "
            "significance)</summary>", "",
            "| response | thesis variable | thesis b (left) | thesis b mirrored (right) | ours b | ours p | "
            "ours significant | sign |",
            "|---|---|---:|---:|---:|---:|:---:|:---:|", *detail, "</details>", ""]
    summary["sign_agreement"] = f"{total}/{n_pairs}"
    summary["top3_overlap"] = {r: f"{v}/3" for r, v in overlaps.items()}
    summary["thesis_first_ranked"] = [
        f"{r} {v}: thesis {bm:+.2f}, ours {o.b:+.2f} (p {pfmt(o.p)}, rank {k} here), "
        f"{'same sign' if a else 'OPPOSITE'}" for r, v, bm, o, a, k in first_agree]
    summary["thesis_first_ranked_same_sign"] = f"{sum(a for *_, a, _k in first_agree)}/{len(first_agree)}"
    summary["disagreements"] = len(disagree)
    summary["disagreements_thesis_abs_lt_1"] = sum(abs(bm) < 1 for _, _, bm, _ in disagree)
    summary["disagreements_not_significant_here"] = [
        f"{r} {v} (thesis {bm:+.2f}, ours {o.b:+.2f})" for r, v, bm, o in disagree if not o.significant]
    summary["disagreements_thesis_abs_ge_1"] = [
        f"{r} {v} (thesis {bm:+.2f}, ours {o.b:+.2f}{'' if o.significant else ', n.s.'})"
        for r, v, bm, o in disagree if abs(bm) >= 1]

    # -- Table 6 -------------------------------------------------------------------------------
    out += ["| response | mR² ours | mR² thesis (Table 6) |", "|---|---:|---:|"]
    for r in responses:
        out.append(f"| {r} | {mr2[r]:.3f} | {thesis_mr2[r]:.3f} |")
    mean_o = statistics.fmean(mr2[r] for r in responses)
    mean_t = statistics.fmean(thesis_mr2[r] for r in responses)
    out += [f"| mean | {mean_o:.3f} | {mean_t:.3f} |", ""]
    best = max(responses, key=lambda r: mr2[r])
    worst = min(responses, key=lambda r: mr2[r])
    summary["mr2_mean"] = f"{mean_o:.3f} (thesis {mean_t:.3f})"
    summary["mr2_best"] = f"{best} {mr2[best]:.3f}"
    summary["mr2_worst"] = f"{worst} {mr2[worst]:.3f}"

    # -- toe regions vs fiber counts -----------------------------------------------------------
    out += ["Toe share = Σ|b| toes / Σ|b| of all 20 variables (toes, fiber counts, IOM skewness).", "",
            "| response | Σ\\|b\\| toes (9) | Σ\\|b\\| fiber counts (9 ligaments + IOM) | \\|b\\| IOM skewness | "
            "toe share | toe share, significant b only | top 3 all toes? | fiber counts / IOM skewness in our "
            "top 6 | significant fiber counts |",
            "|---|---:|---:|---:|---:|---:|:---:|---|---|"]
    shares, sig_shares, all_toes = {}, {}, {}
    max_fiber = None
    for r in responses:
        cs = coefs[r]
        toes = [c for c in cs if c.kind == "toe"]
        fibers = [c for c in cs if c.kind == "fibers"]
        skew = [c for c in cs if c.kind == "skewness"]
        st = sum(abs(c.b) for c in toes)
        sf = sum(abs(c.b) for c in fibers)
        sts = sum(abs(c.b) for c in toes if c.significant)
        sfs = sum(abs(c.b) for c in fibers + skew if c.significant)
        # the share is of all |b|: toes / (toes + fiber counts + IOM skewness)
        share = st / (st + sf + sum(abs(c.b) for c in skew))
        sshare = sts / (sts + sfs) if sts + sfs > 0 else float("nan")
        shares[r], sig_shares[r] = share, sshare
        top = ranked(cs)
        all_toes[r] = all(c.kind == "toe" for c in top[:3])
        non_toe6 = [f"{c.label} {c.b:+.2f}" for c in top[:6] if c.kind != "toe"]
        sig_f = [c.label for c in fibers if c.significant]
        for c in fibers:
            if max_fiber is None or abs(c.b) > abs(max_fiber[1].b):
                max_fiber = (r, c)
        out.append(f"| {r} | {st:.2f} | {sf:.2f} | {sum(abs(c.b) for c in skew):.2f} | {share:.0%} | "
                   f"{sshare:.0%} | {'yes' if all_toes[r] else 'no'} | {', '.join(non_toe6) or '—'} | "
                   f"{', '.join(sig_f) or '—'} |")
    out.append("")
    summary["top3_all_toes"] = f"{sum(all_toes.values())} of {len(responses)}"
    summary["top3_not_all_toes"] = [
        f"{r}: " + ", ".join(f"{c.label} {c.b:+.2f} (rank {k + 1})" for k, c in enumerate(ranked(coefs[r])[:3])
                             if c.kind != "toe") for r in responses if not all_toes[r]]
    summary["toe_share_range"] = f"{min(shares.values()):.0%}–{max(shares.values()):.0%}"
    summary["toe_share_significant_range"] = f"{min(sig_shares.values()):.0%}–{max(sig_shares.values()):.0%}"
    summary["largest_fiber_count_b"] = f"{max_fiber[1].label} {max_fiber[1].b:+.2f} ({max_fiber[0]})"
    fib = [r for r in responses if r.startswith("fibula.")]
    summary["fibula_best_fiber_count_rank"] = {
        r: min((rank_of[r][c.label], c.label) for c in coefs[r] if c.kind == "fibers") for r in fib}
    summary["iom_max_abs_b"] = {
        "n(IOM)": f"{max(abs(by_label[r]['n(IOM)'].b) for r in responses):.2f}",
        "skew(IOM)": f"{max(abs(by_label[r]['skew(IOM)'].b) for r in responses):.2f}"}

    # -- response spread -----------------------------------------------------------------------
    out += [f"Response spread over the {len(ok)} samples (deg, right foot):", "",
            "| response | mean | sd | min | max |", "|---|---:|---:|---:|---:|"]
    for r in responses:
        y = [float(s[r]) for s in ok]
        out.append(f"| {r} | {statistics.fmean(y):+.2f} | {statistics.stdev(y):.2f} | {min(y):+.2f} | "
                   f"{max(y):+.2f} |")
    out.append("")
    return "\n".join(out), summary


def summary_markdown(s: dict) -> str:
    lines = ["<!-- summary numbers quoted by the prose -->", ""]
    for k, v in s.items():
        if isinstance(v, dict):
            lines.append(f"* {k}: " + "; ".join(f"{a}: {b}" for a, b in v.items()))
        elif isinstance(v, list):
            lines.append(f"* {k}:" + ("" if v else " none"))
            lines += [f"  * {x}" for x in v]
        else:
            lines.append(f"* {k}: {v}")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study", type=Path, help="a finished sensitivity study folder (anklec study ... -o DIR)")
    ap.add_argument("--markdown", type=Path, help="write the markdown here instead of stdout")
    ap.add_argument("--no-summary", action="store_true", help="tables only, without the summary list")
    args = ap.parse_args(argv)
    tables, summary = build(args.study)
    text = tables + ("" if args.no_summary else "\n" + summary_markdown(summary))
    if args.markdown:
        args.markdown.write_text(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
