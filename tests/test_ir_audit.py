"""Every IR field has a declared handling in every consumer (anklelang/ir_audit.py), and the
attributes a consumer cannot honour are reported, naming the attribute and its spec line."""
from __future__ import annotations

from pydantic import BaseModel

from anklelang import ir_audit, model as M
from anklelang.model import MaterialCurve, Span
from backends.dart.dynamic import run_dynamic
from backends.dart.static import run_static
from test_dynamic_driver import pull_model

LETTERS = set("UICNWX")


def ir_classes(root=M.Model):
    """Every class reachable from `root` (the IR: Model), by walking field annotations."""
    seen, todo = {}, [root]
    while todo:
        cls = todo.pop()
        if cls.__name__ in seen:
            continue
        seen[cls.__name__] = cls
        for f in cls.model_fields.values():
            stack = [f.annotation]
            while stack:
                t = stack.pop()
                if isinstance(t, type) and issubclass(t, BaseModel):
                    todo.append(t)
                stack += list(getattr(t, "__args__", ()) or ())
    return seen


def test_every_ir_field_has_a_declared_handling_in_every_consumer():
    declared = set(ir_audit.HANDLING)
    fields = {f"{name}.{f}" for name, cls in ir_classes().items() for f in cls.model_fields}
    missing = sorted(fields - declared)
    assert not missing, f"IR fields without a declared handling in anklelang/ir_audit.py: {missing}"
    stale = sorted(declared - fields)
    assert not stale, f"declarations of fields the IR no longer has: {stale}"
    for field, codes in ir_audit.HANDLING.items():
        assert len(codes) == len(ir_audit.CONSUMERS) and set(codes) <= LETTERS, (field, codes)
        for consumer, code in zip(ir_audit.CONSUMERS, codes):
            if code in "WX":  # cannot be honoured: the why is written down
                assert (field, consumer) in ir_audit.NOTES, (field, consumer)


def test_the_walk_finds_a_new_field():
    """The audit is not vacuous: a field added to an IR class shows up in the walk."""
    class Extra(M.Frozen):
        novel: float = 1.0

    class Probe(M.Model):
        extra: Extra | None = None

    found = {f"{name}.{f}" for name, cls in ir_classes(Probe).items() for f in cls.model_fields}
    assert "Extra.novel" in found and "Extra.novel" not in ir_audit.HANDLING


def with_material(model, density):
    mat = MaterialCurve(name="soft", strain=[0.0, 0.1], stress=[0.0, 1.0], density=density,
                        span=Span(file="spec.ankle", line=12, col=3))
    return model.model_copy(update={"materials": [mat]})


def test_unhonoured_attribute_warns_with_its_spec_line_in_the_driver_that_ignores_it():
    model = with_material(pull_model(), 2.0e-9)  # twice the default density: cartilage mass
    dyn = run_dynamic(model, "P")
    warned = [n for n in dyn.notes if "`density`" in n]
    assert len(warned) == 1 and warned[0].startswith("spec.ankle:12:3: warning: material soft")
    assert "dynamic" in warned[0] and "massless" in warned[0]
    # the static driver has no inertia at all: nothing it could honour, nothing to warn about
    assert not [n for n in run_static(model, "P").notes if "`density`" in n]
    # at the default value the attribute changes nothing: no warning
    assert not ir_audit.unhonoured(with_material(pull_model(), 1.0e-9), "dynamic")


def test_body_frame_rotation_warns_in_the_deck():
    from test_dynamic_driver import synthetic_ankle

    model, _ = synthetic_ankle()
    proto = model.protocols[0]
    phases = [ph.model_copy(update={"rotation": ph.rotation.model_copy(update={"frame": "body"}),
                                    "span": Span(file="s.ankle", line=40, col=5)})
              if ph.rotation is not None else ph for ph in proto.phases]
    model = model.model_copy(update={"protocols": [proto.model_copy(update={"phases": phases})]})
    msgs = ir_audit.unhonoured(model, "lsdyna")
    assert msgs and all(m.startswith("s.ankle:40:5: warning:") and "`frame`" in m for m in msgs)
    assert not ir_audit.unhonoured(model, "static") and not ir_audit.unhonoured(model, "dynamic")


def test_a_cannot_honour_field_on_any_named_kind_warns_at_its_block(tmp_path, monkeypatch):
    """The audit finds a named kind's objects through kinds.py, so a new W field on, e.g., a
    ligament warns at each ligament's name (line:10) with no instance reader of its own."""
    from anklelang.compiler import compile_file
    from anklelang.tiny_model import write_tiny_spec

    spec = write_tiny_spec(tmp_path)
    model = compile_file(spec)
    monkeypatch.setitem(ir_audit.HANDLING, "Ligament.toe", "WCCCUC")
    monkeypatch.setitem(ir_audit.NOTES, ("Ligament.toe", "static"), "a reason")
    warned = ir_audit.unhonoured(model, "static")
    lines = spec.read_text().splitlines()
    at = {name: next(n for n, text in enumerate(lines, 1) if text.startswith(f"ligament {name} ")) for name in "AB"}
    assert warned == [f"{spec}:{at[name]}:10: warning: ligament {name}: attribute `toe` (0.5) is not honoured by "
                      "the static backend: a reason" for name in "AB"]
    assert not ir_audit.unhonoured(model, "dynamic")
