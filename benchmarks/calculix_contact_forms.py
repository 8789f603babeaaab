"""Which of ccx 2.20's contact forms measures friction slip on a turned master: the turned-disc case.

    python benchmarks/calculix_contact_forms.py                 # every form at 30 deg
    python benchmarks/calculix_contact_forms.py --angle 60 --form node --form steps

Two discs (tests/test_calculix.py's turned_disc_model: 1 mm cartilage on each face, 50 N, mu 0.1), the top
one turned about its axis, so the contact stays the same and the friction moment is mu N (2/3) R = 0.01667
Nm at any angle if friction opposes the slip.  All the friction goes on one offset side (2 mu at weight 1/2):
"steady" = the talar nodes over the tibia's (unturned) shell, "turned" = the tibial nodes over the turned
talus's shell.  The ratio turned / steady is the share of the moment the turned master keeps.  Forms:

  node   the deck as written (*CONTACT PAIR, TYPE=NODE TO SURFACE)
  steps  the same, the turn split into 3 *STEPs (a new step does not reset ccx's friction reference)
  face   TYPE=SURFACE TO SURFACE (face-to-face penalty) with the deck's TABULAR foundation law; the slave
         faces are rigid wedges under each layer's inner faces, facing the master (ccx pairs opposing faces)
  face-linear  the same with PRESSURE-OVERCLOSURE=LINEAR (2 MPa/mm): face-to-face's TABULAR gives no pressure
  mortar TYPE=MORTAR, LINEAR: ccx refuses slave nodes that are rigid-body (MPC) dependents

Each row: moment steady / turned (Nm), their ratio, ccx wall seconds of the two runs (OMP_NUM_THREADS=1).
Measured (docs/validation.md, session 10): node 0.880 at 30 deg, steps 0.880, face-linear 0.880, face: no
pressure (the talus falls onto its grounding springs), mortar: ccx error.
"""
from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import backends.calculix.contact_cards as CC  # noqa: E402
import backends.calculix.offset_contact as OC  # noqa: E402
from anklelang.results import SimulationError  # noqa: E402
from backends.calculix.solve import run_calculix  # noqa: E402
from backends.calculix.writer import real  # noqa: E402

SLAVE_DEPTH = 1.0  # mm: the face-to-face slave wedges reach this far into their bone


def _face_pair(kind: str, law: str):
    """A _contact_pair writing TYPE=kind, with the deck's table or ccx's LINEAR law."""
    def pair(w, name, slave, master, table, mu, once_per_increment):
        w.line(f"*SURFACE INTERACTION, NAME=I{name}")
        if law == "linear":
            w.line("*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR", "2., 1e-4")
        else:
            w.line("*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=TABULAR")
            w.lines.extend(f"{real(p)}, {real(d)}" for d, p in table)
        if mu > 0:
            w.line("*FRICTION", f"{real(mu)}, {real(CC.stick_slope(mu))}")
        w.line(f"*CONTACT PAIR, INTERACTION=I{name}, TYPE={kind}", f"{slave}, {master}")
    return pair


def _reversed_slaves():
    """write_offset_contact with each side's slave faces as rigid wedges whose top face is the layer's inner
    face: the same place as the layer's S1, facing out of the bone (face-to-face pairs opposing faces)."""
    original = OC.write_offset_contact

    def write(w, model, meshes, contact, sides, layer_faces, body_nodes, info, *args, **kw):
        base_classes = OC.write_classes

        def classes(w_, name, elems, thick, face, master, *rest):
            names = [n for n in layer_faces if np.isin(layer_faces[n].elems, elems).any()]
            ids = []
            for n in names:
                lf = layer_faces[n]
                up = lf.outer - lf.inner
                up /= np.maximum(np.linalg.norm(up, axis=1, keepdims=True), 1e-12)
                ids += OC.wedge_elements(w_, lf.bone, lf.inner - SLAVE_DEPTH * up, lf.inner, lf.triangles,
                                         body_nodes, info, f"{name}{n.upper()}E", f"face-to-face slaves of {n}")
            return base_classes(w_, name, np.array(ids), thick, OC.SURFACE_FACE, master, *rest)

        OC.write_classes = classes
        try:
            return original(w, model, meshes, contact, sides, layer_faces, body_nodes, info, *args, **kw)
        finally:
            OC.write_classes = base_classes
    return write


def _split_turn(model, parts: int):
    """The protocol's rotate phase as `parts` phases of equal angle (one *STEP each)."""
    proto = model.protocols[0]
    press, turn = proto.phases
    rot = turn.rotation.model_copy(update={"angle": turn.rotation.angle / parts})
    phases = [press] + [turn.model_copy(update={"name": f"turn{i + 1}", "rotation": rot,
                                                "steps": max(1, turn.steps // parts)}) for i in range(parts)]
    return model.model_copy(update={"protocols": [proto.model_copy(update={"phases": phases})]})


def one(form: str, angle: float, shares: tuple[float, float], work: Path) -> tuple[float, float]:
    """(moment Nm or nan, ccx wall s) of the turned disc with the friction shares `shares`."""
    from test_calculix import turned_disc_model

    saved = (CC.friction_shares, CC._contact_pair, CC.write_offset_contact, CC.SMALL_SLIDING)
    CC.friction_shares = lambda *a, **k: shares
    try:
        model = turned_disc_model(work, angle_deg=angle)
        if form == "steps":
            model = _split_turn(model, 3)
        if form in ("face", "face-linear"):
            CC._contact_pair = _face_pair("SURFACE TO SURFACE", "linear" if form == "face-linear" else "table")
            CC.write_offset_contact = _reversed_slaves()
        elif form == "mortar":
            CC._contact_pair = _face_pair("MORTAR", "linear")
            CC.write_offset_contact = _reversed_slaves()
        t0 = time.perf_counter()
        try:
            res = run_calculix(model, "F", workdir=work)
        except SimulationError as e:
            msg = re.sub(r"\s+", " ", str(e))[:160]
            print(f"  {form} {shares}: {msg}", file=sys.stderr)
            return float("nan"), time.perf_counter() - t0
        moment = res.value(None, "moment")
        if res.value("talus", "dz") < -5.0:  # fell through onto its grounding springs: no contact pressure
            print(f"  {form} {shares}: no contact pressure (talus dz {res.value('talus', 'dz'):.0f} mm)",
                  file=sys.stderr)
            moment = float("nan")
        return moment, time.perf_counter() - t0
    finally:
        CC.friction_shares, CC._contact_pair, CC.write_offset_contact, CC.SMALL_SLIDING = saved


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--angle", type=float, default=30.0)
    ap.add_argument("--form", action="append", choices=["node", "steps", "face", "face-linear", "mortar"])
    a = ap.parse_args(argv)
    exact = 0.1 * 50.0 * 2.0 / 3.0 * 5.0 / 1000.0
    print(f"turned disc, {a.angle:g} deg; mu N (2/3) R = {exact:.5f} Nm")
    print("| form | moment, friction over the steady master (Nm) | over the turned master (Nm) | turned / steady "
          "| ccx wall (s, both runs) |")
    print("|---|---|---|---|---|")
    for form in a.form or ["node", "steps", "face-linear", "face", "mortar"]:
        with tempfile.TemporaryDirectory(prefix="ccx-forms-") as tmp:
            (Path(tmp) / "s").mkdir()
            (Path(tmp) / "t").mkdir()
            ms, ts = one(form, a.angle, (2.0, 0.0), Path(tmp) / "s")
            mt, tt = one(form, a.angle, (0.0, 2.0), Path(tmp) / "t")
        print(f"| {form} | {ms:.5f} | {mt:.5f} | {mt / ms:.3f} | {ts + tt:.0f} |", flush=True)


if __name__ == "__main__":
    main()
