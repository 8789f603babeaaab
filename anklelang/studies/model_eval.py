"""The real evaluator: set design variables on the compiled model, simulate, read responses.

Built once per worker process from the model's JSON (the IR, so a worker never
needs the spec files or the compiler), then reused for every sample.
"""
from __future__ import annotations

import time

from anklelang.studies.responses import ResponseKey


def model_evaluator(model_json: str, responses: list[str], protocols: list[str] | None = None,
                    driver: str = "static", static_options: dict | None = None):
    """evaluate(params) -> {response: value}; a protocol runs once per sample for all its responses.
    `static_options`: StaticOptions fields the static driver runs every sample with (a sensitivity
    study's: `sensitivity.SAMPLE_STATIC_OPTIONS`)."""
    from anklelang.kernel_cache import announce_compilation
    from anklelang.model import Model

    announce_compilation()  # a worker that has to compile the kernels says so
    model = Model.model_validate_json(model_json)
    keys = [ResponseKey.parse(r) for r in responses]
    default = protocols[0] if protocols else None
    for k in keys:
        if k.protocol is None and default is None:
            raise ValueError(f"response {k.text()!r} names no protocol and the study has none")
    needed = sorted({k.protocol or default for k in keys})
    options = dict(static_options or {}) if driver == "static" else {}
    # the static driver records only the last step where every response of a protocol is read there
    # (no input angle, no peak moment): the same path and answers without ~60 steps of rows
    last_only = {p: driver == "static" and all(k.input_deg is None and k.quantity != "moment"
                                               for k in keys if (k.protocol or default) == p) for p in needed}

    def evaluate(params: dict[str, float]) -> dict[str, float]:
        from backends.dart import simulate

        c0 = time.process_time()
        m = model.with_params(params) if params else model
        c1 = time.process_time()
        runs = {p: simulate(m, p, driver=driver, **({"rows": "last"} if last_only[p] else {}), **options)
                for p in needed}
        c2 = time.process_time()
        evaluate.last_driver = driver_record(driver, runs, options)
        out = {}
        for text, k in zip(responses, keys):
            res = runs[k.protocol or default]
            if k.quantity == "moment":
                out[text] = _peak_moment(res) if k.input_deg is None else res.value(k.bone, "moment", k.input_deg)
            else:
                out[text] = res.value(k.bone, k.quantity, k.input_deg)
        # where the sample's CPU went: the variant (with_params), the simulations (force model and
        # world set-up inside), reading the responses
        evaluate.last_cpu = {"variant": c1 - c0, "simulate": c2 - c1, "responses": time.process_time() - c2}
        return out

    return evaluate


def driver_record(driver: str, runs: dict, options: dict | None = None) -> dict:
    """Which driver's answer a sample stores and why, with what in each run bears on it: the
    static driver's snap-throughs (where the landing is the damped descent's, not a jump's) and
    the directions nothing held (the answer there is the regularisation's), or the dynamic
    run's largest KE/IE (quasi-static when below the thesis's 2.5 %)."""
    per = {}
    for proto, res in runs.items():
        if driver == "static":
            snaps = [n for n in res.notes if n.startswith("snap-through")]
            unheld = [n.split("warning: ", 1)[1].split(" in phase")[0] for n in res.notes
                      if n.startswith("warning: bone") and "no stiffness" in n]
            per[proto] = {"snap_throughs": len(snaps), "unheld": unheld}
        else:
            per[proto] = {"max_ke_ie": float(res.energy_ratio_max)}
    if driver == "static":
        n = sum(p["snap_throughs"] for p in per.values())
        why = ("static: the quasi-static equilibrium path (no inertia, no rate), friction's slip history "
               "carried per load step" + (f"; {n} snap-through(s) followed by a damped descent, so the "
                                          "landing is that of a slow damped process" if n else "")
               + ("; static options " + ", ".join(f"{k}={v}" for k, v in sorted(options.items())) if options else ""))
    else:
        why = "dynamic: explicit damped, mass-scaled run; quasi-static where max KE/IE < 2.5 %"
    return {"driver": driver, "why": why, "protocols": per}


def _peak_moment(res) -> float:
    """The case's peak moment (anklelang.results.peak_moment: the last rotation phase's largest |moment|)."""
    from anklelang.results import peak_moment

    return peak_moment(res)
