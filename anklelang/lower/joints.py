"""Lowering of cartilage layers and contacts."""
from __future__ import annotations

from anklelang import model as M
from anklelang.geometry.cartilage import MIN_THICKNESS
from anklelang.kinds import lowered
from anklelang.lower.build import cartilage_layer, layer_fields
from anklelang.lower.convert import _span
from anklelang.lower.errors import GEOMETRY_ERRORS


class _JointsMixin:
    # -- cartilage & contacts ---------------------------------------------------------------
    def lower_cartilage(self) -> list[M.CartilageLayer]:
        out = []
        for c in self.res.cartilage.values():
            try:
                if c.bone not in self.geo or c.opposing not in self.geo:
                    continue
                th = None if c.thickness is None else c.thickness.value
                opposite = next((o for o in self.res.cartilage.values()
                                 if o.bone == c.opposing and o.opposing == c.bone), None)
                # bare bone on the other side: 0; an auto layer there: None
                opp_th = 0.0 if opposite is None else None if opposite.thickness is None else opposite.thickness.value
                try:
                    lay = cartilage_layer(self.geo[c.bone].world, self.geo[c.opposing].world, c.within, th,
                                          c.max_thickness, c.residual, opp_th)
                except ValueError as exc:
                    self.sink.error(f"cartilage '{c.name}': {exc}", c.span)
                    continue
                if len(lay["points"]) == 0:
                    self.sink.error(f"cartilage '{c.name}': no surface of '{c.bone}' lies within {c.within:g} mm of "
                                    f"'{c.opposing}'", c.span, "increase 'within'")
                    continue
                if float(lay["gap_after"]) < -0.05:
                    self.sink.warning(f"cartilage '{c.name}': the layers interpenetrate by {-lay['gap_after']:.2f} mm "
                                      f"at the tightest point of the joint", c.span,
                                      "the bones nearly touch there and an automatic layer is at least "
                                      f"{MIN_THICKNESS:g} mm thick; a thinner fixed 'thickness' on one side, or an "
                                      "'offset' of a bone, helps")
                out.append(lowered(M.CartilageLayer, c, "cartilage", self.res.defaults, name=c.name, bone=c.bone,
                                   opposing=c.opposing, material=c.material or self.res.defaults.cartilage_material,
                                   **layer_fields(lay, c.thickness is None), span=_span(c.span)))
            except GEOMETRY_ERRORS as exc:  # degenerate input; anything else is a bug and propagates
                self._failed("cartilage", c, exc)
        return out

    def lower_contacts(self, layers: list[M.CartilageLayer]) -> list[M.Contact]:
        d = self.res.defaults
        out = []
        for c in self.res.contacts.values():
            if len(c.bones) != 2:
                continue
            pair = {c.bones[0][0], c.bones[1][0]}
            self._warn_far_apart(c)
            names = [l.name for l in layers if {l.bone, l.opposing} == pair]
            out.append(lowered(M.Contact, c, "contact", d, name=c.name, bone_a=c.bones[0][0], bone_b=c.bones[1][0],
                               layers=names, span=_span(c.span)))
        return out

    def _warn_far_apart(self, c) -> None:
        """A contact between bones that are far apart in the neutral pose is most likely a wrong bone name
        (the reference fibula-calcaneus contact, for eversion, spans 8.9 mm)."""
        from scipy.spatial import cKDTree

        (a, _), (b, _) = c.bones
        if a not in self.geo or b not in self.geo:
            return
        gap = float(cKDTree(self.geo[b].world.vertices).query(self.geo[a].world.vertices, k=1)[0].min())
        if gap > FAR_APART_MM:
            self.sink.warning(f"contact '{c.name}': bones '{a}' and '{b}' are {gap:.1f} mm apart at their closest "
                              f"(mesh vertices, neutral pose); they are not neighbours", c.bones[1][1],
                              "check the bone names: a contact is for bones that touch or nearly touch "
                              f"(within {FAR_APART_MM:g} mm)")


FAR_APART_MM = 12.0  # closest vertices of a contact's two bones in the neutral pose
