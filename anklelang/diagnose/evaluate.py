"""Simulated values at the recorded points, for a candidate mechanism and its parameters.

One `Evaluator` per diagnosis: it compiles the spec once, lets each
candidate change the compiled model, runs the static driver for each recorded protocol and
reads the values where the recordings are.  Signed-distance fields are shared
between all models of a diagnosis (bones never change shape), which is most of
what makes hundreds of runs affordable.
"""
from __future__ import annotations

import io
import pickle
import threading
import time
from collections import OrderedDict
from typing import Callable

import numpy as np

from anklelang.compiler import compile_text
from anklelang.diagnose import lanes, readout
from anklelang.diagnose.mechanisms import Candidate
from anklelang.diagnose.observations import Observations
from anklelang.model import Model
from anklelang.results import RunResult, SimulationError

TOE_RELATIVE_MAX = 0.2  # toe upper bound as a fraction of l0 (thesis section 3.3)
KIN = readout.KIN
SEARCH_STEP = object()  # Evaluator.runs' default step: the evaluator's own (step_deg)


_ACTIVE: "Evaluator | None" = None  # the evaluator a forked worker inherits


def _job(args):
    cand, x, obs, recal, step_deg, share_prefixes = args
    # the parent's step and prefix sharing when it sent the job (the pool may have forked under others)
    _ACTIVE.step_deg, _ACTIVE.share_prefixes = step_deg, share_prefixes
    try:
        return _ACTIVE.z(cand, x, obs, recal)
    except (KeyError, ValueError):  # a parameter the model rejects: the candidate is reported
        return None


def _base_run(args):
    """One protocol of the spec as given at `step` (None: the spec's steps), in a worker (Evaluator.prefetch)."""
    key, proto, step = args
    return _ACTIVE.run_at(_ACTIVE.base, proto, key, step)


def _counted_base_run(args):
    """One protocol of the spec as given at `step`, from its start or sharing this process's stored
    openings: (its result or the driver's error, the force-model passes it took, its CPU seconds)."""
    proto, step, share = args
    return _ACTIVE._counted_run(proto, step, share)


def _task(t):
    fn, args = t
    return fn(args)


class _ForkedPickler(pickle.Pickler):
    """Pickles a job with the objects the workers inherited at the fork (`Evaluator._inherited`: the spec's
    compiled model) written as references.  Why: a restraint candidate carries the model it was built on
    (its struct's "_model", 2.8 MB pickled), so each of its tasks was pickled in the parent and unpickled in
    a worker for a model the worker already holds: 34 ms of CPU a task against 0.3 ms by reference (session
    15, at load 11), ~170 such tasks in the benchmark's null diagnosis, the worker idle while it came."""

    def __init__(self, f, inherited: dict[int, str]):
        super().__init__(f, protocol=pickle.HIGHEST_PROTOCOL)
        self._inherited = inherited

    def persistent_id(self, obj):
        return self._inherited.get(id(obj))  # None: pickled as usual


class _ForkedUnpickler(pickle.Unpickler):
    def persistent_load(self, token):
        return _ACTIVE._inherited_objects[token]


def pack_job(args, inherited: dict[int, str]) -> bytes:
    """`args` as bytes, the inherited objects by reference (_ForkedPickler)."""
    buf = io.BytesIO()
    _ForkedPickler(buf, inherited).dump(args)
    return buf.getvalue()


def _packed_job(blob: bytes):
    """A z_batch job packed by pack_job, in a worker: its references resolved to this process's inherited
    objects (the same content: they are immutable and were copied by the fork)."""
    return _job(_ForkedUnpickler(io.BytesIO(blob)).load())


def _packed_part(blob: bytes):
    """One protocol of a job split by z_batch: (its z, whether its run failed).  Why the flag: a job's model
    whose run fails for any protocol has no runs at all (Evaluator.runs), so one worker scores every point of
    the job PENALTY; a part sees only its own protocol, and z_batch gives the whole job PENALTY from the flag."""
    _ACTIVE._tls.run_failed = False
    z = _packed_job(blob)
    return z, bool(getattr(_ACTIVE._tls, "run_failed", False))


def _forked() -> None:
    """A forked worker's start: the counters' lock anew (the pool forks under it, and a worker added later
    may fork while a stage's thread holds it; the worker has one thread, and its runs count under it)."""
    _ACTIVE._count_lock = threading.Lock()


class Evaluator:
    on_done: Callable[[], None] | None = None  # called as each job of z_batch finishes (a progress bar)
    share_prefixes = True  # protocols of one model share their opening phases (off: every run from the start)
    side_by_side = True  # with several workers, independent stages run at once (parallel.py; off: one by one)

    def __init__(self, text: str, path: str, step_deg: float | None = None, workers: int = 1,
                 contact_resolution: float | None = None, recal_groups: tuple[str, ...] | None = None,
                 data_path: str | None = None):
        self.text, self.path, self.step_deg = text, path, step_deg
        self.data_path = data_path
        self.contact_resolution = contact_resolution
        self.recal_groups = recal_groups
        self._init_work(workers)
        self.base: Model = compile_text(text, path)
        self._runs: dict = {}
        self._prefixes: OrderedDict = OrderedDict()  # model key -> its protocols' shared opening phases

    def _init_work(self, workers: int) -> None:
        """The workers, the lanes that feed them and the run counts (no model: see tests/test_diagnose_lanes.py)."""
        self.workers = max(1, int(workers))
        self._pool = None
        self._dispatch: lanes.Dispatcher | None = None
        self._tls = threading.local()  # the calling thread's lane (in_lane)
        self._count_lock = threading.Lock()
        self.n_runs = 0
        self.n_discarded = 0  # protocol runs done ahead of a decision that made them unneeded (lanes.py)
        self.run_seconds = 0.0
        self.protocol_seconds: dict[str, float] = {}  # protocol -> wall s of its last run here (z_batch's order)
        self.force_evaluations = 0  # contact + fiber passes of the runs in this process (a work count)
        self._inherited: dict[int, str] = {}  # id -> token of the objects the workers inherit (pack_job)
        self._inherited_objects: dict[str, object] = {}
        self._wanted: list[tuple] = []  # runs of the spec as given to do in the background (prefetch)
        self._fetched: dict = {}  # their (key, protocol, step) -> threading.Event, and then the result

    # -- models ---------------------------------------------------------------------------
    def model(self, cand: Candidate | None, x=None, recal: dict | None = None) -> Model:
        m = self.base
        if cand is not None:
            m = cand.apply(m, np.asarray([] if x is None else x, float))
        if recal:
            m = m.with_params(recal)
        return m

    def recal_parameters(self) -> list[tuple[str, float, float, float]]:
        """(path, value, lower, upper) of every existing toe region; bounds 0..0.2 l0 (thesis 3.3)."""
        out = []
        for lig in self.base.ligaments:
            if self.recal_groups is not None and lig.group not in self.recal_groups:
                continue
            path = f"ligament.{lig.name}.toe"
            if path in self.base.parameters:
                out.append((path, lig.toe, 0.0, max(TOE_RELATIVE_MAX * lig.l0, lig.toe)))
        return out

    # -- runs ------------------------------------------------------------------------------
    def force_model(self, model: Model):
        """The model's forces at this diagnosis's contact sampling (contact geometry shared by content)."""
        from anklelang.physics.forces import ForceModel

        kw = {} if self.contact_resolution is None else {"contact_resolution": self.contact_resolution}
        fm = ForceModel(model, **kw)
        self._count_passes(fm)
        return fm

    def _count_passes(self, fm) -> None:
        """Count the force model's passes made from Python (`evaluate`, `energy`) in `force_evaluations`:
        the work of a run, deterministic where its CPU time depends on what else the machine is doing.
        The static driver's compiled Newton loop evaluates inside one call, so there this counts solves,
        snap-through searches and restarts, not iterations (the same order of the steps, measured)."""
        for name in ("evaluate", "energy"):
            inner = getattr(fm, name)

            def counted(*a, _inner=inner, **kw):
                with self._count_lock:
                    self.force_evaluations += 1
                return _inner(*a, **kw)

            setattr(fm, name, counted)

    def prefix_store(self, key):
        """The static driver's store of opening phases for the model of `key` (backends/dart/prefix.py): the
        Table 12 protocols share their preload (gravity and the axial load: ~0.5 s of each 0.6-1.0 s run),
        so a model's later protocols start where its first one left the preload.  A few models are kept
        (a worker given one protocol of a model at a time meets its others soon after)."""
        from backends.dart.prefix import PrefixStore

        store = self._prefixes.get(key)
        if store is None:
            store = self._prefixes[key] = PrefixStore()
            while len(self._prefixes) > PREFIX_MODELS:
                self._prefixes.popitem(last=False)
        self._prefixes.move_to_end(key)
        return store

    def runs(self, model: Model, protocols: list[str], key, share_prefix: bool = True, step=SEARCH_STEP,
             prefixes: bool | None = None) -> dict[str, RunResult] | None:
        """RunResults per protocol, or None if any run fails (cached by `key`).  `share_prefix`: the
        protocols are runs of this one model (`key` names it), so they may share their opening phases.
        `step`: the static driver's step for rotations (None: the spec's; default: the evaluator's search
        step), `prefixes`: share openings at all (default: the evaluator's setting) — passed, not set on the
        evaluator, whose step and setting other threads read while this runs."""
        from backends.dart import simulate

        step_deg = self.step_deg if step is SEARCH_STEP else step
        sharing = self.share_prefixes if prefixes is None else prefixes
        out = {}
        fm = None
        for proto in protocols:
            k = (key, proto, step_deg)  # the search step and the spec's steps are different runs
            if k not in self._runs and k in self._fetched:
                self._take_fetched(k)
            if k not in self._runs:
                if fm is None:
                    fm = self.force_model(model)
                t0 = time.perf_counter()
                opts = {"step_deg": step_deg} if step_deg else {}
                if share_prefix and sharing:
                    opts["prefix_store"] = self.prefix_store(key)
                try:
                    self._runs[k] = simulate(model, proto, driver="static", force_model=fm, **opts)
                except SimulationError as exc:
                    self._runs[k] = exc
                seconds = time.perf_counter() - t0
                if step_deg == self.step_deg:  # what a split job's part costs: the dearest go out first
                    self.protocol_seconds[proto] = seconds
                self._book(self.lane(), 1, seconds)
            r = self._runs[k]
            if isinstance(r, SimulationError):
                return None
            out[proto] = r
        return out

    def predict(self, cand: Candidate | None, x, obs: Observations, recal: dict | None = None,
                model_override: Model | None = None) -> np.ndarray:
        """Simulated values at `obs` as the laboratory recorded them (NaN where a run failed or an
        angle was not reached): through the data set's marker frames and zero pose, or the ones a
        candidate proposes (readout.py)."""
        x = np.atleast_1d(np.asarray([] if x is None else x, float))
        physics = cand is not None and cand.changes_physics
        key = (cand.key if physics else None, tuple(np.round(x, 9)) if physics else (),
               tuple(sorted((recal or {}).items())), id(model_override) if model_override else None)
        protos = obs.protocols()
        per_protocol = getattr(cand, "apply_for", None)
        if model_override is not None:
            runs = self.runs(model_override, protos, key)
        elif per_protocol is not None:
            runs = {}
            base = self.model(None, None, recal)
            for p in protos:
                r = self.runs(per_protocol(base, p, x), [p], key, share_prefix=False)  # a model per protocol
                if r is None:
                    runs = None
                    break
                runs.update(r)
        else:
            runs = self.runs(self.model(cand if physics else None, x, recal), protos, key)
        if runs is None:
            self._tls.run_failed = True  # (a split job's part: z_batch fails the whole job, _packed_part)
            return np.full(len(obs), np.nan)
        change = cand.view(x) if cand is not None and model_override is None else {}
        tare_runs = self.tare_runs(change, recal, protos, key)
        if tare_runs is False:
            self._tls.run_failed = True
            return np.full(len(obs), np.nan)
        return self.read(runs, obs, model_override or self.base, change, tare_runs)

    def tare_runs(self, change: dict, recal, protos: list[str], key):
        """The runs a tare part-way through a rotation is read from: the spec's own steps (at a coarse search
        step the line between two steps 10 deg apart is off by up to 4 SDs, docs/diagnosis.md session 12;
        the recorded angles lie on the search steps, search_steps.py, so only the tare pose needs them).
        None: read it from the search-step runs themselves; False: those runs failed."""
        if not (self.step_deg and readout.in_rotation(change.get("zero", (None,))[0])):
            return None
        out = self.runs(self.model(None, None, recal), protos, key, step=None)
        return False if out is None else out

    def view(self, model: Model, change: dict | None) -> tuple[dict, str | None]:
        """(marker frames by bone, zero pose) through which the lab recorded: `model`'s data set view of the
        recordings, changed by a candidate's `view` (Candidate.view)."""
        marks, zero = readout.dataset_view(model, self.data_path)
        change = change or {}
        return {**marks, **change.get("markers", {})}, (change["zero"][0] if "zero" in change else zero)

    def read(self, runs: dict[str, RunResult], obs: Observations, model: Model, change: dict | None = None,
             tare_runs: dict[str, RunResult] | None = None) -> np.ndarray:
        """The recorded points of `obs` read from `runs` (by protocol) through `model`'s data set view (its
        marker frames and zero pose) and a candidate's `change` of it; NaN for a protocol not in `runs`.
        `tare_runs`: the runs the zero pose is read from (default `runs`)."""
        out = np.full(len(obs), np.nan)
        marks, zero = self.view(model, change)
        for i in range(len(obs)):
            run = runs.get(obs.protocol[i])
            if run is None:
                continue
            xin = obs.input_deg[i]
            xin = None if not np.isfinite(xin) else float(xin)
            try:
                out[i] = readout.as_recorded(run, obs.bone[i], obs.quantity[i], xin, marks.get(obs.bone[i]), zero,
                                             zero_run=(tare_runs or {}).get(obs.protocol[i]))
            except KeyError:
                out[i] = np.nan
        return out

    def run_at(self, model: Model, protocol: str, key, step_deg: float | None) -> RunResult | SimulationError:
        """One protocol of the model of `key` at `step_deg` (None: the spec's steps): its result, or the
        driver's error saying where and why it failed (cached like `runs`)."""
        self.runs(model, [protocol], key, step=step_deg)
        return self._runs[(key, protocol, step_deg)]

    def unrecorded(self, cand: Candidate | None, x, obs: Observations, recal: dict | None = None) -> dict:
        """Every kinematic channel of every bone at the recorded cases and angles, for this candidate
        (what *another* measurement would show); {(case, bone, quantity, angle): value}.  Read as the lab
        would record it: through the data set's marker frames and zero pose and the candidate's change of
        them (a tare zeroes every channel; read raw, a tare and a physical change were compared as if the
        lab had tared only the recorded channels)."""
        x = np.atleast_1d(np.asarray([] if x is None else x, float))
        physics = cand is not None and cand.changes_physics
        key = (cand.key if physics else None, tuple(np.round(x, 9)) if physics else (),
               tuple(sorted((recal or {}).items())), None)
        protos = obs.protocols()
        runs = self.runs(self.model(cand if physics else None, x, recal), protos, key)
        if runs is None:
            return {}
        change = cand.view(x) if cand is not None else {}
        marks, zero = self.view(self.base, change)
        tare = self.tare_runs(change, recal, protos, key) if readout.in_rotation(zero) and not physics else None
        if tare is False:
            return {}
        out = {}
        seen = set()
        for c, p, a in zip(obs.case, obs.protocol, obs.input_deg):
            if (c, a) in seen or not np.isfinite(a):
                continue
            seen.add((c, a))
            for bone in [b.name for b in self.base.bones if b.name != self.base.ground]:
                for q in KIN:
                    try:
                        out[(c, bone, q, float(a))] = readout.as_recorded(runs[p], bone, q, float(a),
                                                                          marks.get(bone), zero,
                                                                          zero_run=(tare or {}).get(p))
                    except KeyError:
                        pass
        return out

    def z_batch(self, jobs: list[tuple]) -> list[np.ndarray]:
        """z for many (cand, x, obs, recal) jobs, on forked workers when there are several;
        `on_done()`, when set, is called as each job finishes, in order (a progress bar).

        A job runs on one worker, its protocols one after the other, so they share their opening phases
        (Evaluator.prefix_store: the preload once per model); the jobs that would leave a worker idle
        (`split_jobs`: a refit's line-search point, the last of an odd batch) are split by protocol, the
        dearest protocol first, so they still run in parallel.  Workers are forked after the first runs, so
        they inherit the compiled model and the contact geometry; what they simulate is not cached back
        (each job is new anyway).
        """
        done = self.on_done or (lambda: None)
        if self.workers <= 1:
            out = []
            for j in jobs:
                try:
                    out.append(self.z(*j))
                except (KeyError, ValueError):
                    out.append(None)
                done()
            return out
        lane = self.lane()
        dispatch = self._dispatcher()
        split = self.split_jobs(len(jobs), dispatch.busy_without(lane))
        parts, owners = [], []
        for i, (cand, x, obs, recal) in enumerate(jobs):
            if i < len(jobs) - split:
                parts.append((cand, x, obs, recal))
                owners.append((i, np.ones(len(obs), bool)))
        whole = len(parts)  # parts[:whole] are whole jobs, the rest split jobs' protocols
        tail = []  # the split jobs' protocols, the dearest first (the whole jobs are already on their way)
        for i in range(len(jobs) - split, len(jobs)):
            cand, x, obs, recal = jobs[i]
            for proto in obs.protocols():
                tail.append((-self.protocol_seconds.get(proto, 0.0), len(tail), i, proto))
        for _cost, _seq, i, proto in sorted(tail):
            cand, x, obs, recal = jobs[i]
            mask = obs.protocol == proto
            parts.append((cand, x, obs.subset(mask), recal))
            owners.append((i, mask))
        out = [np.zeros(len(j[2])) for j in jobs]
        left = [1 if i < len(jobs) - split else len(j[2].protocols()) for i, j in enumerate(jobs)]
        runs = sum(len(j[2].protocols()) for j in jobs)  # protocol runs, however they were split
        try:
            tasks = [(_packed_job if n < whole else _packed_part,
                      pack_job((*p, self.step_deg, self.share_prefixes), self._inherited))
                     for n, p in enumerate(parts)]
            failed = set()  # split jobs a part of which had a failed run: PENALTY everywhere, as on one worker
            for n, ((i, mask), z) in enumerate(zip(owners, dispatch.imap(tasks, lane))):
                if n >= whole:
                    z, run_failed = z
                    if run_failed:
                        failed.add(i)
                if z is None or out[i] is None:
                    out[i] = None
                elif i in failed:
                    out[i][:] = PENALTY
                else:
                    out[i][mask] = z
                left[i] -= 1
                if left[i] == 0:
                    done()
        finally:
            self._book(lane, runs)
        return out

    def split_jobs(self, n: int, busy: bool) -> int:
        """How many of a batch's n jobs (the last ones) go to the workers split by protocol.

        A job on one worker runs its protocols one after the other and shares their opening phases
        (prefix_store: the preload once); split, each worker that takes a part runs the preload again, but
        the parts run side by side.  So only jobs that would leave a worker idle are split: all of them when
        there are fewer jobs than workers (a refit's line-search point), else the last round's remainder
        (3 or 9 jobs on 2 workers: the last job alone on one worker while the other idles), and none while
        other lanes' work keeps the workers busy.  What a job computes does not depend on how it was
        split (each protocol run is deterministic, and a restored opening is the same computation)."""
        if busy or self.workers <= 1:
            return 0
        return n if n < self.workers else n % self.workers

    # -- lanes: stages that feed the pool side by side (lanes.py, parallel.py) ---------------------
    @property
    def concurrent(self) -> bool:
        """Whether stages may run side by side (threads of this process sharing the workers)."""
        return self.workers > 1 and self.side_by_side

    def lane(self) -> lanes.Lane:
        """The lane of the calling thread's work (lanes.MAIN outside `in_lane`)."""
        return getattr(self._tls, "lane", lanes.MAIN)

    def in_lane(self, lane: lanes.Lane):
        """Context: this thread's batches go to the pool in `lane` (its priority; cancelled with it)."""
        ev = self

        class _In:
            def __enter__(self):
                ev._tls.lane = lane
                return lane

            def __exit__(self, *exc):
                ev._tls.lane = lanes.MAIN
                return False

        return _In()

    def cancel(self, lane: lanes.Lane) -> None:
        """Stop a lane's work: its pending tasks are dropped, its thread raises lanes.Cancelled.  The runs
        a booked lane holds are discarded now (its work may have finished before it was found unneeded),
        and those it books later when its thread ends (parallel._Worker): never committed."""
        lane.cancelled = True
        if self._dispatch is not None:
            self._dispatch.cancel(lane)
        self.discard(lane)

    def commit(self, lane: lanes.Lane) -> None:
        """A booked lane's runs were used: count them as the diagnosis's own (n_runs)."""
        with self._count_lock:
            self.n_runs += lane.runs
            lane.runs = 0

    def discard(self, lane: lanes.Lane) -> None:
        """A booked lane's runs were done ahead of a decision that made them unneeded (n_discarded)."""
        with self._count_lock:
            self.n_discarded += lane.runs
            lane.runs = 0

    def _book(self, lane: lanes.Lane, runs: int, seconds: float = 0.0) -> None:
        """Count protocol runs (and the seconds of those run here): held by a booked lane until it is
        committed or discarded, else the diagnosis's at once.  Every counter of the evaluator is written
        under `_count_lock`: the stages' threads (lanes) share them."""
        with self._count_lock:
            if lane.booked:
                lane.runs += runs
            else:
                self.n_runs += runs
            self.run_seconds += seconds

    def prefetch(self, key, protocols: list[str], step_deg: float | None) -> None:
        """Run these protocols of the spec as given (the evaluator's model of `key`) on the workers in the
        background, at the lowest urgency, so that the parent's own later call (`runs`, `run_at`: the
        report's simulations at the spec's steps) finds them done instead of running them one after the
        other while the workers idle.  Only with workers; the results are the parent's own runs' (a run is
        deterministic) and are counted when the parent takes them, as if it had run them."""
        if self.workers <= 1:
            return
        self._wanted += [(key, p, step_deg) for p in protocols if (key, p, step_deg) not in self._runs]
        if self._dispatch is not None:
            self._start_prefetch()

    def _start_prefetch(self) -> None:
        wanted = [w for w in self._wanted if w not in self._fetched and w not in self._runs]
        self._wanted = []
        if not wanted:
            return
        for w in wanted:
            self._fetched[w] = threading.Event()
        lane = lanes.Lane(BACKGROUND, filler=True)
        dispatch = self._dispatch

        def fetch():
            try:
                for w, r in zip(wanted, dispatch.imap([(_base_run, w) for w in wanted], lane)):
                    ready = self._fetched[w]
                    self._fetched[w] = r
                    ready.set()
            except BaseException:  # (closed, or a worker's error): the parent runs what is missing itself
                pass
            finally:
                for w in wanted:
                    if isinstance(self._fetched.get(w), threading.Event):
                        ready = self._fetched.pop(w)
                        ready.set()

        threading.Thread(target=fetch, daemon=True).start()

    def _take_fetched(self, k) -> bool:
        """The background run of `k` (prefetch), waited for and stored as the parent's own; False if there
        is none or it failed (the parent then runs it: the driver's error is raised where it happens)."""
        got = self._fetched.get(k)
        if isinstance(got, threading.Event):
            got.wait()
            got = self._fetched.get(k)
        if got is None or isinstance(got, (threading.Event, SimulationError)):
            return False
        self._runs[k] = got
        self._book(self.lane(), 1)
        return True

    def base_runs(self, requests: list[tuple[str, float | None]], share_prefix: bool = False) -> list[tuple]:
        """(result or SimulationError, force-model passes, CPU s) of each (protocol, step) of the spec as
        given, every one a worker task of its own (with several workers; else here, in order, and kept).
        What the workers ran is kept here only through `adopt_run` (search_steps decides which)."""
        if self.workers <= 1:
            return [self._counted_run(p, s, share_prefix) for p, s in requests]
        return list(self._dispatcher().imap([(_counted_base_run, (p, s, share_prefix)) for p, s in requests],
                                            self.lane()))

    def adopt_run(self, proto: str, step: float | None, result) -> None:
        """A run of the spec as given made elsewhere (base_runs) kept and counted as this evaluator's own."""
        k = (BASE_MODEL, proto, step)
        if k not in self._runs:
            self._runs[k] = result
            self._book(self.lane(), 1)

    def _counted_run(self, proto: str, step: float | None, share: bool) -> tuple:
        k = (BASE_MODEL, proto, step)
        w0, t0 = self.force_evaluations, time.process_time()
        self.runs(self.base, [proto], BASE_MODEL, step=step, prefixes=share)
        return self._runs[k], self.force_evaluations - w0, time.process_time() - t0

    def _dispatcher(self) -> lanes.Dispatcher:
        with self._count_lock:  # the first batch of several threads at once forks one pool
            if self._pool is None:
                import multiprocessing as mp

                global _ACTIVE
                _ACTIVE = self
                # what the workers hold from the fork, sent by reference (pack_job): the compiled spec, an
                # immutable IR object (Frozen); a model made later is pickled by value
                base = getattr(self, "base", None)  # (none in the tests' analytic stand-in)
                if base is not None:
                    self._inherited_objects = {"base": base}
                    self._inherited = {id(base): "base"}
                self._pool = mp.get_context("fork").Pool(self.workers, initializer=_forked)
                self._dispatch = lanes.Dispatcher(self._pool, self.workers, _task)
                self._start_prefetch()
            return self._dispatch

    def close(self) -> None:
        if self._pool is not None:
            self._dispatch.close()
            self._pool.terminate()
            self._pool.join()
            self._pool = self._dispatch = None

    def z(self, cand, x, obs: Observations, recal: dict | None = None, **kw) -> np.ndarray:
        """Normalised residuals; failed points get a large, finite penalty."""
        z = obs.normalised(self.predict(cand, x, obs, recal, **kw))
        return np.where(np.isfinite(z), z, PENALTY)


PENALTY = 50.0
BASE_MODEL = (None, (), (), None)  # the key of the spec as given (predict with no candidate; pipeline.BASE_KEY)
BACKGROUND = 10 ** 6  # the lane of prefetched runs: after every other lane's work
PREFIX_MODELS = 8  # models whose opening phases an evaluator keeps (Evaluator.prefix_store)
