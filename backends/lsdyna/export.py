"""Write a Model + protocol as an LS-DYNA keyword deck (mm, tonne, s, N).

The mapping (documented in docs/lsdyna.md): rigid bones as triangle shells
with *MAT_RIGID and *PART_INERTIA (the IR's mass, centre of mass, inertia);
cartilage as wedge solids with *MAT_LOW_DENSITY_FOAM; each ligament/IOM fiber
as a discrete spring with a per-ligament tension-only force curve; the
protocol as load ramps and angular-velocity pulses with birth/death windows.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import jinja2
import numpy as np

from anklelang.ir_audit import unhonoured
from anklelang.model import Model
from backends.fe import cartilage_mesh, curves, ids
from backends.lsdyna import fmt
from backends.lsdyna.schedule import build_schedule, mat_rigid_constraints

SHELL_THICKNESS = 0.1  # mm: rigid bone shells; contact sees +-0.05 mm
BONE_E, BONE_PR = 17000.0, 0.3  # MPa: cortical bone, only sets LS-DYNA's contact penalty
FOAM_DAMP = 0.1  # *MAT_057 viscous coefficient, recommended 0.05-0.5
DT2MS = -2.0e-5  # s: mass-scaled time step for a quasi-static explicit run
TSSFAC = 0.9
FIBER_LCINT = 2000  # curve discretisation so a ~1 mm toe is resolved to ~0.04 mm
OUTPUT_SAMPLES = 500


@dataclass
class DeckInfo:
    """What was written, for the CLI summary and the tests."""

    path: Path
    protocol: str
    end_time: float
    n_nodes: int
    n_shells: int
    n_solids: int
    n_discrete: int
    part_ids: dict[str, int] = field(default_factory=dict)
    fiber_elements: dict[str, tuple[int, int]] = field(default_factory=dict)  # owner -> first, last
    fiber_curves: dict[str, int] = field(default_factory=dict)  # owner -> curve ID
    rotation_curves: list[tuple[str, str, int]] = field(default_factory=list)  # phase, bone, curve
    load_curves: list[int] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def export_deck(model: Model, protocol: str, path) -> DeckInfo:
    """Render the deck for `protocol` to `path` and return a summary of its contents."""
    proto = model.protocol(protocol)
    sched = build_schedule(model, proto)
    world_meshes = {b.name: cartilage_mesh.world_mesh(b) for b in model.bones}
    extra_nodes: dict[str, list[int]] = {b.name: [] for b in model.bones}
    layers, foams, warnings = _cartilage(model, world_meshes, extra_nodes)
    fibers = _fibers(model, extra_nodes)
    bones = _bones(model, sched, world_meshes, extra_nodes)
    contacts = _contacts(model, world_meshes)
    end = sched.end_time
    rate_lines, rate_warning = _rate_dependence(model, proto.name)
    context = dict(
        model_name=model.name, protocol_name=proto.name,
        source_file=model.source_file or "(built in memory)", source_hash=model.source_hash[:16] or "-",
        title=fmt.text(f"{model.title or model.name} - protocol {proto.name}", 80),
        end_time=end, tssfac=TSSFAC, dt2ms=DT2MS, out_dt=end / OUTPUT_SAMPLES, plot_dt=end / 50,
        sec_shell=ids.SEC_SHELL, sec_solid=ids.SEC_SOLID, sec_discrete=ids.SEC_DISCRETE,
        shell_t=SHELL_THICKNESS, bones=bones, layers=layers, foams=foams, fibers=fibers,
        contacts=contacts, rate_lines=rate_lines, windows=sched.windows, vectors=sched.vectors, loads=sched.loads,
        motions=sched.motions, gravity=_gravity(model, end),
        curves=[dict(id=c.id, title=c.title, lcint=c.lcint, points=list(zip(c.xs, c.ys)))
                for c in sched.curves],
    )
    text = _environment().get_template("deck.k.j2").render(**context)
    text = "\n".join(_cut_comment(line) for line in text.splitlines()) + "\n"
    out = Path(path)
    out.write_text(text, encoding="ascii")
    return DeckInfo(
        path=out, protocol=proto.name, end_time=end,
        n_nodes=sum(len(b["nodes"]) for b in bones) + sum(len(c["nodes"]) for c in layers)
        + sum(len(f["nodes"]) for f in fibers),
        n_shells=sum(len(b["shells"]) for b in bones),
        n_solids=sum(len(c["solids"]) for c in layers),
        n_discrete=sum(f["n"] for f in fibers),
        part_ids={**{b["name"]: b["pid"] for b in bones}, **{c["name"]: c["pid"] for c in layers},
                  **{f["name"]: f["pid"] for f in fibers}},
        fiber_elements={f["name"]: (f["first"], f["last"]) for f in fibers},
        fiber_curves={f["name"]: f["pid"] for f in fibers},
        rotation_curves=list(sched.rotation_curves),
        load_curves=sorted({l.curve for l in sched.loads}),
        warnings=warnings + sched.warnings + ([rate_warning] if rate_warning else []) + unhonoured(model, "lsdyna"),
    )


def _rate_dependence(model: Model, protocol: str) -> tuple[list[str], str | None]:
    """($ comment lines, warning) when the model's fiber stiffness depends on the loading rate.

    The deck keeps one force curve per ligament, written at the reference rate (the spec's
    stiffness values); `anklec run` scales them by the protocol's factor, so say so.
    """
    rd = model.rate_dependence
    if rd is None:
        return [], None
    ref = float(np.degrees(rd.reference_rate))
    rate = model.protocol_rate(protocol)
    factor = model.stiffness_factor(protocol)
    at = f"{float(np.degrees(rate)):g} deg/s" if rate is not None else "no rotation"
    lines = [
        "RATE DEPENDENCE (spec block rate_dependence): anklec run scales every",
        f"fiber stiffness by max(0.05, 1 + {rd.stiffening:.6g} ln(rate / {ref:g} deg/s)).",
        "The fiber curves below are written at the reference rate",
        f"{ref:g} deg/s (factor 1); protocol {protocol} ({at}) runs in anklec",
        f"run with factor {factor:.6g}.  To reproduce that, set SFO = {factor:.6g}",
        "on every fiber *DEFINE_CURVE_TITLE below.",
    ]
    head = (f"the model has rate-dependent fiber stiffness (rate_dependence): the deck's fiber curves are at the "
            f"reference rate {ref:g} deg/s")
    if factor == 1.0:
        warning = (f"{head}; protocol {protocol} ({at}) runs with factor 1, so the deck matches `anklec run` "
                   "here, but a deck of a protocol at another rate does not")
    else:
        warning = (f"{head}, while `anklec run` scales them by {factor:.6g} for protocol {protocol} ({at}): the deck "
                   f"is a different model unless SFO = {factor:.6g} is set on the fiber curves (see the $ comment)")
    return lines, warning


def _gravity(model: Model, end_time: float) -> dict | None:
    """The bones' weights (Model.gravity) as *LOAD_BODY_PARTS on the bone parts (their *PART_INERTIA mass
    at its centre of mass; cartilage stays weightless, as in the drivers) and *LOAD_BODY_X/Y/Z on a
    constant curve.  LS-DYNA's body load is a base acceleration: the force acts opposite to it, so
    the scale factors are minus the gravity vector's components."""
    if model.gravity is None:
        return None
    g = np.asarray(model.gravity.acceleration, float)
    parts = [ids.bone_part(model, b.name) for b in model.bones if b.name != model.ground and b.mass > 0]
    rows = ["".join(fmt.integer(pid) for pid in parts[i:i + 8]) for i in range(0, len(parts), 8)]
    return dict(psid=ids.GRAVITY_PART_SET, part_rows=rows, curve=ids.GRAVITY_CURVE, end=max(end_time, 1e-3) * 2,
                components=[(axis, float(-g[k])) for k, axis in enumerate("XYZ") if abs(g[k]) > 0])


def _environment() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(Path(__file__).parent / "templates")),
        undefined=jinja2.StrictUndefined, keep_trailing_newline=True, trim_blocks=True,
        autoescape=False)
    env.filters.update(
        i8=lambda v: fmt.integer(v, 8), i10=lambda v: fmt.integer(v, 10),
        r10=lambda v: fmt.real(v, 10), r16=lambda v: fmt.real(v, 16), r20=lambda v: fmt.real(v, 20),
        row8=lambda vs: "".join(fmt.integer(v, 8) for v in vs),
        row10=lambda vs: "".join(fmt.integer(v, 10) for v in vs),
        title80=lambda v: fmt.text(v, 80), title70=lambda v: fmt.text(v, 70))
    return env


def _cut_comment(line: str) -> str:
    return line[:80].rstrip() if line.startswith("$") else line.rstrip()


def _bones(model, sched, meshes, extra_nodes):
    out = []
    for bone in model.bones:
        pid = ids.bone_part(model, bone.name)
        mesh = meshes[bone.name]
        nodes = [(ids.entity(pid, k + 1), *map(float, v)) for k, v in enumerate(mesh.vertices)]
        shells = [(ids.entity(pid, k + 1), *(ids.entity(pid, int(i) + 1) for i in f))
                  for k, f in enumerate(mesh.faces)]
        cmo, con1, con2 = mat_rigid_constraints(sched.rigid_fixed[bone.name])
        I = np.asarray(bone.inertia, float)
        out.append(dict(
            name=bone.name, pid=pid, nodes=nodes, shells=shells, density=bone.density,
            e=BONE_E, pr=BONE_PR, cmo=cmo, con1=con1, con2=con2, mass=bone.mass, com=bone.com,
            inertia=(I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2]),
            extra_nodes=sorted(extra_nodes[bone.name])))
    return out


def _cartilage(model, meshes, extra_nodes):
    layers = []
    used_materials = []
    meshed, warnings = cartilage_mesh.mesh_layers(model, meshes)
    for layer, lm in meshed:
        pid = ids.cartilage_part(model, layer.name)
        n = len(lm.inner)
        node_ids = [ids.entity(pid, k + 1) for k in range(2 * n)]
        xyz = np.vstack([lm.inner, lm.outer])
        solids = []
        for k, tri in enumerate(lm.triangles):
            local = cartilage_mesh.wedge_nodes(tri, n)
            solids.append((ids.entity(pid, k + 1), *(node_ids[i] for i in local)))
        segments = [tuple(node_ids[n + int(i)] for i in tri) for tri in lm.triangles]
        extra_nodes[layer.bone].extend(node_ids[:n])
        if layer.material not in used_materials:
            used_materials.append(layer.material)
        layers.append(dict(
            name=layer.name, bone=layer.bone, opposing=layer.opposing, pid=pid,
            mid=ids.material_curve(model, layer.material),
            nodes=[(node_ids[k], *map(float, xyz[k])) for k in range(2 * n)],
            solids=solids, segments=segments))
    foams = []
    for name in used_materials:
        mat = model.material(name)
        e, s = np.asarray(mat.strain, float), np.asarray(mat.stress, float)
        slope = float(np.max(np.diff(s) / np.diff(e)))
        cid = ids.material_curve(model, name)
        foams.append(dict(name=name, mid=cid, curve=cid, density=mat.density, e=slope,
                          damp=FOAM_DAMP, points=list(zip(mat.strain, mat.stress))))
    return layers, foams, warnings


def _fibers(model, extra_nodes):
    out = []
    for owner, fs in model.fiber_sets():
        pid = ids.fiber_part(model, owner)
        origin, insertion, rest = fs.arrays()
        nodes, elements = [], []
        for j in range(fs.n):
            a, b = ids.entity(pid, 2 * j + 1), ids.entity(pid, 2 * j + 2)
            nodes += [(a, *map(float, origin[j])), (b, *map(float, insertion[j]))]
            # LS-DYNA measures deflection from the initial length minus OFFSET, so an offset of
            # (initial length - rest length) makes elongation = L - rest_length.
            offset = float(np.linalg.norm(insertion[j] - origin[j]) - rest[j])
            elements.append((ids.entity(pid, j + 1), a, b, offset))
            extra_nodes[fs.origin_bone].append(a)
            extra_nodes[fs.insertion_bone].append(b)
        xs, ys = curves.fiber_force_curve(fs.toe, fs.stiffness)
        out.append(dict(
            name=owner, pid=pid, n=fs.n, origin_bone=fs.origin_bone, insertion_bone=fs.insertion_bone,
            toe=f"{fs.toe:.4g}", stiffness=f"{fs.stiffness:.4g}", first=ids.entity(pid, 1),
            last=ids.entity(pid, fs.n), lcint=FIBER_LCINT, points=list(zip(xs, ys)),
            nodes=nodes, elements=elements))
    return out


def _contacts(model, meshes):
    out = []
    layer_of = {(c.bone, c.name): c for c in model.cartilage}
    for k, contact in enumerate(model.contacts):
        sides = []
        for bone in (contact.bone_a, contact.bone_b):
            mine = [n for n in contact.layers if (bone, n) in layer_of]
            if mine:
                sides.append((ids.cartilage_part(model, mine[0]), 0, f"cartilage {mine[0]}"))
            else:
                sides.append((ids.bone_part(model, bone), 3, f"bone {bone}"))
        kind = " vs ".join(s[2] for s in sides)
        sfs = 1.0
        if all(s[1] == 3 for s in sides):
            sfs = _bony_penalty_scale(contact.bony_stiffness,
                                      [meshes[contact.bone_a], meshes[contact.bone_b]])
            kind += f" (bony, ~{contact.bony_stiffness:g} N/mm^3)"
        out.append(dict(id=k + 1, name=contact.name, kind=kind, friction=contact.friction,
                        surfa=sides[0][0], surfatyp=sides[0][1],
                        surfb=sides[1][0], surfbtyp=sides[1][1], sfs=sfs))
    return out


SLSFAC = 0.1  # LS-DYNA's default penalty scale (*CONTROL_CONTACT)


def _bony_penalty_scale(stiffness: float, meshes) -> float:
    """SFSA/SFSB so LS-DYNA's shell penalty (SLSFAC*K*A/diagonal per segment) gives
    `stiffness` N/mm^3 (pressure per mm of overlap) on a segment of mean diagonal."""
    bulk = BONE_E / (3.0 * (1.0 - 2.0 * BONE_PR))
    longest_edges = [np.linalg.norm(m.vertices[m.faces] - m.vertices[np.roll(m.faces, 1, axis=1)],
                                    axis=2).max(axis=1).mean() for m in meshes]
    diag = float(np.mean(longest_edges))
    return stiffness * diag / (SLSFAC * bulk)
