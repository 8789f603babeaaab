"""Geometry builders shared by the lowering and by parameter variants (`variant.apply_parameters`).

A spec's ligaments, IOM and cartilage are built here from IR-level inputs (world meshes,
resolved sites, placement points), and a study variant that changes a fiber count or a
thickness rebuilds them through the same functions, so a variant equals a recompiled spec.
Results are memoised by content (`cache.py`: mesh hashes and input values), so a variant
reuses whatever the compile, or an earlier variant, already built.  The diagnosis can use
`ligament_fibers` for a candidate ligament between two sites.
"""
from __future__ import annotations

import numpy as np

from anklelang import model as M
from anklelang.lower.cache import _key, _memo
from anklelang.lower.convert import _vecs


def world_mesh(model: M.Model, bone: str):
    """A compiled model's bone mesh in world coordinates (meshes and transforms are cached)."""
    from anklelang.geometry.meshes import load_mesh, transformed

    b = model.bone(bone)
    return transformed(load_mesh(b.mesh_file), b.T)


def spread_ends(world, site: M.Site, n: int) -> np.ndarray:
    """`n` fiber end points spread over a site (geometry.sites.spread_site); ValueError if they do not fit."""
    from anklelang.geometry.sites import spread_site

    c, d = np.asarray(site.center), np.asarray(site.direction)
    d2 = None if site.direction2 is None else np.asarray(site.direction2)
    return _memo(_key("spread", world, c, site.width, d, n, site.width2, d2),
                 lambda: spread_site(world, c, site.width, d, n, site.width2, d2))


def fiber_set(origin_bone: str, insertion_bone: str, o, i, toe: float, k: float) -> M.FiberSet:
    """The IR fibers between end points `o` and `i` (rest lengths = neutral-pose distances)."""
    rest = np.linalg.norm(np.asarray(i) - np.asarray(o), axis=1)
    return M.FiberSet(origin_bone=origin_bone, insertion_bone=insertion_bone, origin=_vecs(o), insertion=_vecs(i),
                      rest_length=[float(x) for x in rest], toe=toe, stiffness=k)


def ligament_fibers(world_o, site_o: M.Site, world_i, site_i: M.Site, n: int, toe: float, k: float) -> M.FiberSet:
    """A ligament's `n` fibers between two sites (same ordering on both); ValueError if a site cannot hold them."""
    return fiber_set(site_o.bone, site_i.bone, spread_ends(world_o, site_o, n), spread_ends(world_i, site_i, n),
                     toe, k)


def iom_fibers(tib_world, fib_world, distal_tibia, distal_fibula, proximal, n: int, skewness: float,
               first_spacing: float):
    """(tibia ends, fibula ends, positions along `proximal`) of an IOM's fibers (geometry.iom.place_iom)."""
    from anklelang.geometry.iom import place_iom

    dt, df, prox = (np.asarray(x, float) for x in (distal_tibia, distal_fibula, proximal))
    return _memo(_key("iom", tib_world, fib_world, dt, df, prox, n, skewness, first_spacing),
                 lambda: place_iom(tib_world, fib_world, dt, df, prox, n, skewness, first_spacing))


def cartilage_layer(world, opposing_world, within: float, thickness: float | None, max_thickness: float,
                    residual: float, opposing_thickness: float | None) -> dict:
    """A cartilage layer's sample points (geometry.cartilage.build_layer); thickness None = auto,
    opposing_thickness None = the opposing layer is auto, 0 = bare bone."""
    from anklelang.geometry.cartilage import build_layer

    kw = {} if opposing_thickness is None else {"opposing_thickness": opposing_thickness}
    return _memo(_key("layer", world, opposing_world, within, thickness, max_thickness, residual, opposing_thickness),
                 lambda: build_layer(world, opposing_world, within, thickness, max_thickness, residual=residual, **kw))


def layer_fields(lay: dict, auto: bool) -> dict:
    """The IR fields of a CartilageLayer that its built geometry determines."""
    th = np.broadcast_to(np.asarray(lay["thickness"], float), (len(lay["points"]),))
    return {"points": _vecs(lay["points"]), "normals": _vecs(lay["normals"]),
            "areas": [float(a) for a in lay["areas"]], "thickness": [float(t) for t in th],
            "auto_thickness": auto, "gap_before": float(lay["gap_before"]), "gap_after": float(lay["gap_after"])}
