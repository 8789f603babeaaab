"""report.html of `anklec study`: the study's markdown tables, figures and files on one page.

The study kinds already write their results as markdown (tables.md, comparison.md,
identifiability.md, table11.md), CSVs and PNGs; this page gathers them, with the
markdown tables as HTML tables, so every command's output folder opens the same way.
"""
from __future__ import annotations

from pathlib import Path

from anklelang.report import Section, Table, csv_links, figures_in, write_report

MARKDOWN_ORDER = ("comparison.md", "tables.md", "table11.md", "identifiability.md")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def markdown_section(path: Path) -> Section:
    """One section from a markdown file: `# heading`, paragraphs as notes, pipe tables as tables."""
    heading, paras, tables, para, block = path.name, [], [], [], []

    def flush_block():
        if len(block) >= 2:
            rows = [_cells(b) for b in block[2:]] if set(block[1].replace("|", "").strip()) <= set("-: ") \
                else [_cells(b) for b in block[1:]]
            tables.append(Table(_cells(block[0]), rows))
        block.clear()

    for line in path.read_text().splitlines() + [""]:
        s = line.strip()
        if s.startswith("|"):
            if para:
                paras.append(" ".join(para))
                para.clear()
            block.append(s)
            continue
        flush_block()
        if s.startswith("#"):
            if heading == path.name and s.startswith("# "):
                heading = s.lstrip("#").strip()
            elif s.lstrip("#").strip():
                paras.append(s.lstrip("#").strip())
        elif s:
            para.append(s)
        elif para:
            paras.append(" ".join(para))
            para.clear()
    return Section(f"{heading} ({path.name})", notes=paras, tables=tables)


def write_study_report(out_dir, model, study) -> Path:
    """Write out_dir/report.html from what the study wrote into out_dir."""
    out = Path(out_dir)
    vary = ", ".join(f"{v.path} [{v.lower:g}, {v.upper:g}]" for v in study.variables)
    intro = Section("Study", text=f"{study.kind} study {study.name!r} of model {model.name}: protocols "
                                  f"{', '.join(study.protocols) or '—'}"
                                  + (f"; data {study.data}" if study.data else "")
                                  + (f"; responses {', '.join(study.responses)}" if study.responses else "")
                                  + (f"; {len(study.variables)} variables: {vary}" if study.variables else "") + ".")
    mds = sorted(out.glob("*.md"), key=lambda p: (MARKDOWN_ORDER.index(p.name) if p.name in MARKDOWN_ORDER
                                                  else len(MARKDOWN_ORDER), p.name))
    sections = [intro] + [markdown_section(p) for p in mds]
    figs = figures_in(out)
    if figs:
        sections.append(Section("Figures", figures=figs))
    sections.append(Section("Files", links=csv_links(out) + [p.name for p in mds]))
    return write_report(out, f"anklec study: {study.name}", sections, meta=Path(model.source_file).name)


def finish(out_dir, model, study, code: int) -> int:
    """Write the report after a study command; a report failure is a warning, never an error."""
    import sys

    try:
        write_study_report(out_dir, model, study)
    except Exception as exc:  # noqa: BLE001 - the study's own files are already written
        print(f"warning: report.html not written: {exc}", file=sys.stderr)
    return code
