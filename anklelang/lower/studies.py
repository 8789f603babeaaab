"""Lowering of studies (design variables and their bounds) and the model's parameter table."""
from __future__ import annotations


from anklelang import model as M
from anklelang import kinds as K
from anklelang.lower.convert import _span
from anklelang.kinds import ir_value
from anklelang.params import PathError, declared_design, expand_path, param_attr
from anklelang.resolve import Resolved
from anklelang.resolve.decls import MAX_FIBERS
from anklelang.schema import Bad, Terms


class _StudiesMixin:
    def lower_studies(self, params: dict[str, float], l0: dict[str, float]) -> list[M.Study]:
        out = []
        for st in self.res.studies.values():
            variables: list[M.DesignVariable] = []
            seen = set()
            for item in st.vary:
                try:
                    paths = expand_path(self.res, item.path)
                except PathError:
                    continue  # reported by the resolver
                for path in paths:
                    if path in seen:
                        self.sink.error(f"study '{st.name}' varies '{path}' twice", item.span)
                        continue
                    seen.add(path)
                    var = self._variable(st, item, path, params, l0)
                    if var is not None:
                        variables.append(var)
            self._check_sample_count(st, variables)
            out.append(M.Study(name=st.name, kind=st.kind, variables=variables,
                               protocols=[n for n, _ in st.protocols], data=st.data[0] if st.data else None,
                               responses=[r for r, _ in st.responses], options=dict(st.options),
                               span=_span(st.span)))
        return out

    def _check_sample_count(self, st, variables) -> None:
        """A sensitivity study fits one coefficient per variable plus the intercept: fewer samples than
        that is a spec that `anklec study` would refuse only after the model is built, so say it here."""
        if st.kind != "sensitivity" or not variables:
            return
        n = st.options.get("samples", 100)
        if not isinstance(n, int) or isinstance(n, bool) or n > len(variables) + 1:
            return  # a wrong type is reported where the option is read
        where = st.option_spans.get("samples", st.span)
        given = "" if "samples" in st.options else " (the default)"
        self.sink.error(f"study '{st.name}': {n} samples{given} cannot fit its {len(variables)} design "
                        "variables and the intercept", where,
                        f"write 'samples {max(10 * len(variables), len(variables) + 2)}' or more "
                        "(the thesis used 1000 samples for 20 variables)")

    def _path_blame(self, path: str) -> list:
        """[(decl, (field,))] of a canonical parameter path (for _BlameSink), [] for a protocol force."""
        kind, name, fld = path.split(".")[0], path.split(".")[1], path.split(".")[-1]
        table = K.NAMED[kind].table if kind in K.NAMED else None
        decl = getattr(self.res, table, {}).get(name) if table and kind != "protocol" else None
        return [(decl, (fld,))] if decl is not None else []

    def _variable(self, st, item, path, params, l0) -> M.DesignVariable | None:
        if path not in params:
            return None  # its object failed to lower (already reported)
        default = params[path]
        kind, name, fld = path.split(".")[0], path.split(".")[1], path.split(".")[-1]
        attr = param_attr(path)
        integer = attr.integer
        if item.relative is not None:
            lo, hi = item.relative[0] * l0[f"{kind}.{name}"], item.relative[1] * l0[f"{kind}.{name}"]
        elif item.bounds_terms:
            t = Terms(item.bounds_terms, item.span, "vary")
            try:
                (lo, hi), gsp = t.values(attr.dim, "bounds [lower, upper]", count=2)
                t.end()
                if lo >= hi:
                    raise Bad(f"lower bound {lo:g} must be less than upper bound {hi:g}", gsp)
                if integer and (lo != int(lo) or hi != int(hi) or lo < 1):
                    raise Bad("fiber-count bounds must be positive integers", gsp)
                if integer and hi > MAX_FIBERS:
                    raise Bad(f"fiber count {hi:g} is too large (at most {MAX_FIBERS})", gsp,
                              "the thesis uses at most 152 fibers per ligament; a study samples the whole range")
                least = attr.sign
                if least and (lo < 0 or (lo == 0 and least == ">")):
                    raise Bad(f"the lower bound of '{path}' must be {least} 0 (as every {fld} value)", gsp,
                              "a study samples the whole range, so both bounds must be valid values")
            except Bad as b:
                self.sink.error(b.message, b.span, b.hint)
                return None
        else:
            d = declared_design(self.res, path)
            if d is None:
                return None
            lo, hi = d.lower, d.upper
        shortest = getattr(self, "shortest_fiber", {}).get(f"{kind}.{name}")
        if fld == "toe" and shortest is not None and hi >= shortest:
            self.sink.warning(f"study '{st.name}': the upper bound {hi:g} mm of '{path}' is not shorter than its "
                              f"shortest fiber ({shortest:.2f} mm); samples from there on leave that fiber slack "
                              "throughout", item.span, "lower the bound (a toe region is a slack length shorter "
                              "than the fiber), e.g. 'relative [0, 0.2]' of the mean rest length")
        if not lo <= default <= hi:
            self.sink.warning(f"study '{st.name}': current value {default:g} of '{path}' is outside "
                              f"[{lo:g}, {hi:g}]; the default is clipped into the bounds", item.span,
                              blame=self._path_blame(path))
            default = min(max(default, lo), hi)
        return M.DesignVariable(path=path, lower=float(lo), upper=float(hi), default=float(default), integer=integer)


def parameters_of(res: Resolved, lowered: dict[str, list], protocols) -> dict[str, float]:
    """Every addressable numeric path -> current value (IR units): each lowered object's
    parameter attributes (kinds.py), then every phase force of a phase with one load."""
    p: dict[str, float] = {}
    for kind, objects in lowered.items():
        for obj in objects:
            for a in K.KINDS[kind].params:
                p[f"{kind}.{obj.name}.{a.name}"] = ir_value(obj, a)
    for pr in protocols:
        decl = res.protocols[pr.name]
        for ph_decl, ph in zip(decl.phases, pr.phases):
            if len(ph_decl.loads) == 1:
                p[f"protocol.{pr.name}.{ph.name}.force"] = ph_decl.loads[0].force
    return p
