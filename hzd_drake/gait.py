"""An optimized gait (paper §III, c*_v): what the six-domain HZD optimization found, saved as a
self-describing JSON file, re-checkable against a rebuilt program, and sampled in time.

A :class:`Gait` satisfies the controllers' ``controllers.gait.GaitLike`` protocol (``alpha``,
``phase_range``, ``tau_range``, ``v_hip``, ``duration``, keyed by domain) and carries the
collocation node states ``states[domain]["q"|"v"|…][k]`` that ``closed_loop.gait_state`` starts
a simulation from.

File format ``hzd-drake-gait``, version 1 (JSON; arrays are nested lists, row = node)::

    format            "hzd-drake-gait"
    version           1
    subject           {name, height_m [m], mass_kg [kg], sex, anthropometry}
    model_sha256      sha256 (hex) of the full model's dynamics: ``Model(subject).urdf_text``
                      without visual and collision geometry (``urdf.dynamics_text``)
    human_data        {kind: "shipped", name, sha256} — ``human_data.shipped_data(name)`` — or
                      {kind: "file", name, path (absolute), sha256}; sha256 of the file's bytes
    options           the ``collocation.GaitOptions`` fields (angle_sigma_rad [rad],
                      torque_reference_nm [N·m], stride_time_s [s] or null, duration_bounds
                      [× nominal duration], period_bounds [× stride time], min_phase_increase
                      [phase-variable units], max_torque_jump_nm [N·m] or null (absent: null), …)
    solver            {name, status, success, iterations (or null), solve_time_s [s], cost [–]}
    max_constraint_violation   re-evaluated at the stored values, in each constraint's units
    units             the unit of every stored quantity (the table below), for the reader
    coordinates       paper names of the columns of q, v, a (Drake's position order)
    actuators         names of the columns of u
    joints            rows of alpha (``human_data.JOINTS``)
    cycle             domain names in cycle order, rhs first
    alpha             {segment: (6, degree+1)} Bézier coefficients [rad] per segment
                      (rhs, rts_rhl, lhs, lts_lhl; rts+rhl and lts+lhl share one)
    domains           {domain: {
        segment, tau_range [segment parameter s, (2,)],
        duration_s [s], start_s [s, from the cycle's start],
        phase_range   (δ⁰, δᶠ) [m, per ``phase``] in the state-based rts, rhl;
                      (t₀, t₀ + T) [s, cycle time] in the time-based rhs, lhs, lts, lhl
        v_hip_mps     v^d_hip [m/s] in rts, null elsewhere
        contacts, lambda_rows [[point, axis], …] (``domain_dynamics.constraint_rows``)
        t_s (N,) [s, from the domain's entry], q (N, 11) [m, rad], v (N, 11) [m/s, rad/s],
        a (N, 11) [m/s², rad/s²], u_nm (N, 6) [N·m], lambda_n (N, m) [N]
        exit_impulse  null after an identity reset, else {into, rows [[point, axis], …],
                      value_ns (rows,) [N·s]}: the impulse Λ of the impact at the domain's exit
    }}

N = 2K + 1 Hermite–Simpson nodes per domain, K = options.intervals; node k at t = k T/(N−1).
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import hashlib
import json
import math
import os
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from hzd_drake import human_data as hd
from hzd_drake.atomic import atomic_path
from hzd_drake.collocation import F_SCALE, IMPULSE_SCALE, U_SCALE, GaitOptions, GaitProgram
from hzd_drake.gait_optimization import SolveReport, max_violation
from hzd_drake.hybrid import six_domain_walk
from hzd_drake.model import COORDINATES, Model
from hzd_drake.outputs import output_names
from hzd_drake.phase import TIME_PHASE_DOMAINS
from hzd_drake.subject import Subject, SubjectError, reference_subject
from hzd_drake.urdf import dynamics_text

FORMAT = "hzd-drake-gait"
VERSION = 1
UNITS = {
    "length": "m", "angle": "rad", "time": "s", "velocity": "m/s, rad/s", "acceleration": "m/s^2, rad/s^2",
    "torque": "N*m", "force": "N", "impulse": "N*s", "v_hip": "m/s",
}
ANGLE_COORDINATES = ("q_pitch", *hd.JOINTS)


class GaitFileError(ValueError):
    """A gait file is missing, malformed, or belongs to another subject, model or data set."""


def _sha256(data: bytes | str) -> str:
    return hashlib.sha256(data.encode() if isinstance(data, str) else data).hexdigest()


def model_sha256(model: Model) -> str:
    """The hash a gait records of its model: the URDF's dynamics, not its contact geometry."""
    return _sha256(dynamics_text(model.urdf_text))


def _describe(subject: Subject) -> str:
    return f"{subject.name!r} ({subject.height_m:g} m, {subject.mass_kg:g} kg, {subject.sex}, {subject.anthropometry})"


# --------------------------------------------------------------------------- human data


@dataclass(frozen=True)
class HumanDataSource:
    """Where the human data α^H came from, so the program can be rebuilt from the same data."""

    kind: str  # "shipped" or "file"
    name: str
    sha256: str
    path: str | None = None

    @classmethod
    def of(cls, data: hd.HumanData, path: str | os.PathLike | None = None) -> HumanDataSource:
        """The source of ``data``: the CSV at ``path``, or else the shipped data set of its name.
        Refuses when the file (or shipped set) does not hold ``data``."""
        if path is not None:
            path = Path(path).resolve()
            source = cls("file", data.name, _sha256(path.read_bytes()), str(path))
        elif data.name in hd.SHIPPED_FILES:
            source = cls("shipped", data.name, _sha256(_shipped_bytes(data.name)))
        else:
            raise ValueError(f"human data {data.name!r} is not a shipped data set; pass the path of its CSV file")
        if not _same_data(source.load(), data):
            raise ValueError(f"human data {data.name!r} differs from the data in {source.label()}")
        return source

    def label(self) -> str:
        return f"human-data file {self.path}" if self.kind == "file" else f"shipped data set {self.name!r}"

    def load(self) -> hd.HumanData:
        """The data, after checking that it is byte-for-byte what the gait was optimized on."""
        try:
            raw = Path(self.path).read_bytes() if self.kind == "file" else _shipped_bytes(self.name)
        except (OSError, KeyError) as error:
            raise GaitFileError(f"cannot read the gait's {self.label()}: {error}") from error
        if _sha256(raw) != self.sha256:
            raise GaitFileError(f"the gait's {self.label()} has changed since the gait was optimized "
                                f"(sha256 {_sha256(raw)[:12]}…, the gait was made from {self.sha256[:12]}…)")
        name = Path(self.path).stem if self.kind == "file" else self.name
        return hd.parse_human_data(raw.decode(), name=name)


def _shipped_bytes(name: str) -> bytes:
    return resources.files("hzd_drake").joinpath("data").joinpath(hd.SHIPPED_FILES[name]).read_bytes()


def _same_data(a: hd.HumanData, b: hd.HumanData) -> bool:
    return np.array_equal(a.percent, b.percent) and np.array_equal(a.matrix(), b.matrix())


# --------------------------------------------------------------------------- the gait


@dataclass(eq=False)
class DomainTrajectory:
    """One domain of the gait: its §III parameters and its collocation nodes (SI, unscaled)."""

    name: str
    segment: str
    contacts: tuple[str, ...]
    lambda_rows: tuple[tuple[str, str], ...]
    duration: float
    start: float  # time of entry from the cycle's start
    phase_range: tuple[float, float]
    tau_range: tuple[float, float]
    v_hip: float | None
    t: np.ndarray  # (N,) from the domain's entry
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    u: np.ndarray  # (N, 6) N·m
    lam: np.ndarray  # (N, m) N
    impulse_into: str | None = None
    impulse_rows: tuple[tuple[str, str], ...] = ()
    impulse: np.ndarray | None = None  # (rows,) N·s


@dataclass(eq=False)
class Gait:
    """An optimized gait (module docstring). Build it with :meth:`from_solution` or :meth:`load`."""

    subject: Subject
    model_sha256: str
    human_data: HumanDataSource
    options: GaitOptions
    solver: str
    status: str
    success: bool
    iterations: int | None
    solve_time_s: float
    cost: float
    max_constraint_violation: float
    coordinates: tuple[str, ...]
    actuators: tuple[str, ...]
    segment_alpha: dict[str, np.ndarray]  # rows in human_data.JOINTS order
    domains: dict[str, DomainTrajectory]  # in cycle order

    # -- the controllers' protocol (controllers.gait.GaitLike) -------------------------------------
    @property
    def cycle(self) -> tuple[str, ...]:
        return tuple(self.domains)

    @property
    def alpha(self) -> dict[str, np.ndarray]:
        """Per domain, the rows of its segment's α for ``output_names(domain)`` (full view)."""
        return {d.name: self.segment_alpha[d.segment][[hd.JOINTS.index(n) for n in output_names(d.name)[1]]]
                for d in self.domains.values()}

    @property
    def phase_range(self) -> dict[str, tuple[float, float]]:
        return {d.name: d.phase_range for d in self.domains.values()}

    @property
    def tau_range(self) -> dict[str, tuple[float, float]]:
        return {d.name: d.tau_range for d in self.domains.values()}

    @property
    def v_hip(self) -> dict[str, float]:
        return {d.name: d.v_hip for d in self.domains.values() if d.v_hip is not None}

    @property
    def duration(self) -> dict[str, float]:
        return {d.name: d.duration for d in self.domains.values()}

    @property
    def states(self) -> dict[str, dict[str, np.ndarray]]:
        """Node arrays per domain: t, q, v, a, u (N·m), lam (N) — ``closed_loop`` reads q, v."""
        return {d.name: {"t": d.t, "q": d.q, "v": d.v, "a": d.a, "u": d.u, "lam": d.lam}
                for d in self.domains.values()}

    # -- time ----------------------------------------------------------------------------------
    @property
    def period(self) -> float:
        """The stride time: the sum of the domain durations."""
        return self._timeline.period

    @property
    def stride_length(self) -> float:
        """Forward progression q_x over one cycle (the periodicity constraint leaves it free)."""
        return self._timeline.stride_length

    @functools.cached_property
    def _timeline(self) -> _Timeline:
        return _Timeline(self)

    def _locate(self, t: float) -> tuple[DomainTrajectory, float, int]:
        """(domain, time since its entry, whole cycles before t) of time t."""
        if not math.isfinite(t):
            raise ValueError(f"time must be finite, got {t}")
        line = self._timeline
        cycles = math.floor(t / line.period)
        within = t - cycles * line.period
        domain = line.domains[max(bisect.bisect_right(line.starts, within) - 1, 0)]
        return domain, min(max(within - domain.start, 0.0), domain.duration), cycles

    def domain_at(self, t: float) -> str:
        """The domain active at time t (cycle time, periodic); a domain holds [entry, exit)."""
        return self._locate(t)[0].name

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
        """(q, v, u, domain) at time t from the start of rhs, periodic with q_x advanced by the
        stride per cycle.

        Between consecutive nodes: q is the cubic Hermite on (q, q̇ = v) and v the cubic Hermite on
        (v, v̇ = a) — each exact at the nodes, and on a converged Hermite–Simpson solution each
        reproduces the scheme's own cubic (whose midpoint condition is the Hermite midpoint);
        u is linear."""
        d, tau, cycles = self._locate(t)
        line = self._timeline
        times = line.node_times[d.name]
        k = min(max(bisect.bisect_right(times, tau) - 1, 0), len(times) - 2)
        h = times[k + 1] - times[k]
        s = (tau - times[k]) / h
        q = _hermite(d.q[k], d.q[k + 1], d.v[k], d.v[k + 1], h, s)
        v = _hermite(d.v[k], d.v[k + 1], d.a[k], d.a[k + 1], h, s)
        u = (1.0 - s) * d.u[k] + s * d.u[k + 1]
        q[line.x] += cycles * line.stride_length
        return q, v, u, d.name

    # -- from a solved program -------------------------------------------------------------------
    @classmethod
    def from_solution(cls, program: GaitProgram, report: SolveReport,
                      human_data_path: str | os.PathLike | None = None) -> Gait:
        """The gait at ``report.x`` of ``program``; ``human_data_path`` names the CSV the
        program's data was read from (None: a shipped data set). The constraint violation is
        re-evaluated at the gait's own (unscaled, then rescaled) values, not copied."""
        prog, x = program.prog, np.asarray(report.x, float)

        def value(variables):
            return x[prog.FindDecisionVariableIndices(list(np.ravel(variables)))].reshape(np.shape(variables))

        model = program.model
        domains, start = {}, 0.0
        for i, dv in enumerate(program.domains):
            domains[dv.name] = _domain_from_variables(program, dv, program.domains[(i + 1) % len(program.domains)],
                                                      value, start)
            start += domains[dv.name].duration
        gait = cls(
            subject=program.subject, model_sha256=model_sha256(model),
            human_data=HumanDataSource.of(program.data, human_data_path), options=program.options,
            solver=report.solver, status=report.status, success=bool(report.success),
            iterations=None if report.iterations is None else int(report.iterations),
            solve_time_s=float(report.solve_time_s), cost=float(report.cost), max_constraint_violation=math.nan,
            coordinates=tuple(sorted((c.paper for c in COORDINATES), key=model.index)),
            actuators=tuple(model.actuator_names()),
            segment_alpha={name: value(alpha) for name, alpha in program.alpha.items()}, domains=domains,
        )
        gait.max_constraint_violation = gait.reevaluate(program)
        return gait

    # -- re-checking ------------------------------------------------------------------------------
    def decision_vector(self, program: GaitProgram) -> np.ndarray:
        """``program``'s decision vector holding this gait's values (scaled as the NLP's)."""
        self._check_matches(program)
        prog = program.prog
        x = np.full(prog.num_vars(), np.nan)

        def put(variables, values):
            x[prog.FindDecisionVariableIndices(list(np.ravel(variables)))] = np.ravel(values)

        for dv in program.domains:
            d = self.domains[dv.name]
            for variables, values in ((dv.q, d.q), (dv.v, d.v), (dv.a, d.a), (dv.u, d.u / U_SCALE),
                                      (dv.lam, d.lam / F_SCALE)):
                put(variables, values)
        self.put_parameters(program, put)
        if np.isnan(x).any():
            raise ValueError(f"the gait leaves {int(np.isnan(x).sum())} decision variable(s) of the program unset")
        return x

    def put_parameters(self, program: GaitProgram, put) -> None:
        """Hand ``put(variables, values)`` the mesh-independent decision values: durations,
        v_hip^d, impulses, α and the segments' (δ⁰, δᶠ) — shared by ``decision_vector`` and the
        mesh-refinement guess (``gait_optimization.guess_from_gait``)."""
        for dv in program.domains:
            d = self.domains[dv.name]
            put([dv.T], [d.duration])
            if dv.v_hip.size:
                put(dv.v_hip, [d.v_hip])
            if dv.name in program.impulses:
                put(program.impulses[dv.name], d.impulse / IMPULSE_SCALE)
        for name, alpha in program.alpha.items():
            put(alpha, self.segment_alpha[name])
        for name, phase in program.segment_phase.items():
            # The segment's (δ⁰, δᶠ) from its first domain's δ and τ ranges (τ is affine in δ).
            d = next(d for d in self.domains.values() if d.segment == name)
            (lo, hi), (t_lo, t_hi) = d.phase_range, d.tau_range
            span = (hi - lo) / (t_hi - t_lo)
            put(phase, (lo - t_lo * span, lo - t_lo * span + span))

    def _check_matches(self, program: GaitProgram) -> None:
        """Refuse a program of another mesh, cycle or contact layout than the gait's."""
        problems = []
        if program.options.nodes != self.options.nodes:
            problems.append(f"{program.options.nodes} nodes per domain, the gait has {self.options.nodes}")
        if tuple(program.order) != self.cycle:
            problems.append(f"cycle {program.order}, the gait has {list(self.cycle)}")
        for dv in program.domains:
            d = self.domains.get(dv.name)
            if d is not None and tuple(map(tuple, dv.rows)) != d.lambda_rows:
                problems.append(f"contact rows {dv.rows} in {dv.name}, the gait has {list(d.lambda_rows)}")
            wanted = program.impulses.get(dv.name, np.zeros(0)).size
            if d is not None and (0 if d.impulse is None else d.impulse.size) != wanted:
                problems.append(f"an exit impulse of {wanted} rows in {dv.name}, the gait has another")
        if problems:
            raise ValueError("the program does not match the gait: " + "; ".join(problems))

    def reevaluate(self, program: GaitProgram) -> float:
        """The largest constraint violation of ``program`` at this gait's values."""
        return max_violation(program, self.decision_vector(program))

    def program(self) -> GaitProgram:
        """The gait optimization this gait came from, rebuilt from the stored subject, human data
        and options; refuses when the model or the data have changed since."""
        program = GaitProgram(self.subject, self.human_data.load(), self.options)
        if model_sha256(program.model) != self.model_sha256:
            raise GaitFileError(f"the model of subject {_describe(self.subject)} has changed since the gait was "
                                f"optimized (model sha256 {model_sha256(program.model)[:12]}…, "
                                f"the gait's {self.model_sha256[:12]}…)")
        return program

    # -- file ----------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write the gait to ``path`` atomically: a temporary file beside it, then os.replace, so
        a failure leaves neither a half-written file nor the temporary behind."""
        path = Path(path)
        with atomic_path(path) as temporary, open(temporary, "w") as stream:
            json.dump(_to_document(self), stream, indent=1, allow_nan=False)
            stream.write("\n")
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, subject: Subject | None = None) -> Gait:
        """Read and validate a gait file; with ``subject``, refuse a gait made for another subject
        or another model of it (``model_sha256``). A warm start is only a guess and is loaded
        without ``subject``."""
        path = Path(path)
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as error:
            raise GaitFileError(f"cannot read gait file {path}: {error}") from error
        try:
            document = json.loads(text)
        except json.JSONDecodeError as error:
            raise GaitFileError(f"gait file {path} is not valid JSON ({error})") from None
        gait = _from_document(_Fields(document, "", str(path)))
        if subject is not None:
            _check_subject(gait, subject, path)
        return gait


class _Timeline:
    """A gait's cycle as lookup tables for ``Gait.sample``, built once: it runs at every tick of
    the simulated wearer (1 kHz), where rebuilding them cost a third of its time. A gait is not
    modified after it is built (``dataclasses.replace`` makes a new one, with new tables)."""

    def __init__(self, gait: Gait):
        self.domains = list(gait.domains.values())
        self.starts = [d.start for d in self.domains]
        self.node_times = {d.name: d.t.tolist() for d in self.domains}
        self.period = float(sum(d.duration for d in self.domains))
        self.x = gait.coordinates.index("q_x")
        first, last = self.domains[0], self.domains[-1]
        self.stride_length = float(last.q[-1, self.x] - first.q[0, self.x])


def _hermite(x0, x1, d0, d1, h, s):
    """The cubic with values x0, x1 and rates d0, d1 at the ends of an interval of length h, at
    s ∈ [0, 1] of it."""
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * x0 + (s3 - 2 * s2 + s) * h * d0
            + (-2 * s3 + 3 * s2) * x1 + (s3 - s2) * h * d1)


def _domain_from_variables(program: GaitProgram, dv, nxt, value, start: float) -> DomainTrajectory:
    """The domain's values at the solution (``value`` maps variables to values), unscaled."""
    segment, _ = hd.domain_segment(dv.name)
    duration = float(value([dv.T])[0])
    phase_range, tau_range = program.domain_phase(dv, value)
    if dv.name in TIME_PHASE_DOMAINS:  # cycle time, as the controllers count it
        phase_range = (start, start + duration)
    impulse = program.impulses.get(dv.name)
    return DomainTrajectory(
        name=dv.name, segment=segment.name, contacts=tuple(dv.contacts), lambda_rows=tuple(map(tuple, dv.rows)),
        duration=duration, start=start, phase_range=phase_range, tau_range=tau_range,
        v_hip=float(value(dv.v_hip)[0]) if dv.v_hip.size else None,
        t=dv.node_fraction * duration, q=value(dv.q), v=value(dv.v), a=value(dv.a),
        u=U_SCALE * value(dv.u), lam=F_SCALE * value(dv.lam).reshape(dv.lam.shape),
        impulse_into=None if impulse is None else nxt.name,
        impulse_rows=() if impulse is None else tuple(map(tuple, nxt.rows)),
        impulse=None if impulse is None else IMPULSE_SCALE * value(impulse),
    )


def _check_subject(gait: Gait, subject: Subject, path: Path) -> None:
    """Refuse a gait for another subject, or for an older model of the same subject."""
    expected = model_sha256(Model(subject))
    if expected == gait.model_sha256:
        return
    if subject == gait.subject:
        raise GaitFileError(f"gait file {path} was optimized on an older model of subject {_describe(subject)}: "
                            f"model sha256 {gait.model_sha256[:12]}…, the current model has {expected[:12]}…; "
                            "re-run the optimization")
    raise GaitFileError(f"gait file {path} is for subject {_describe(gait.subject)} (model sha256 "
                        f"{gait.model_sha256[:12]}…), not for subject {_describe(subject)} (model sha256 "
                        f"{expected[:12]}…)")


# --------------------------------------------------------------------------- JSON document


def _to_document(gait: Gait) -> dict:
    return {
        "format": FORMAT,
        "version": VERSION,
        "subject": dataclasses.asdict(gait.subject),
        "model_sha256": gait.model_sha256,
        "human_data": {k: v for k, v in dataclasses.asdict(gait.human_data).items() if v is not None},
        "options": dataclasses.asdict(gait.options),
        "solver": {"name": gait.solver, "status": gait.status, "success": gait.success,
                   "iterations": gait.iterations, "solve_time_s": gait.solve_time_s, "cost": gait.cost},
        "max_constraint_violation": gait.max_constraint_violation,
        "units": UNITS,
        "coordinates": list(gait.coordinates),
        "actuators": list(gait.actuators),
        "joints": list(hd.JOINTS),
        "cycle": list(gait.cycle),
        "alpha": {name: alpha.tolist() for name, alpha in gait.segment_alpha.items()},
        "domains": {d.name: _domain_document(d) for d in gait.domains.values()},
    }


def _domain_document(d: DomainTrajectory) -> dict:
    impulse = None if d.impulse is None else {
        "into": d.impulse_into, "rows": [list(r) for r in d.impulse_rows], "value_ns": d.impulse.tolist()}
    return {
        "segment": d.segment, "tau_range": list(d.tau_range), "duration_s": d.duration, "start_s": d.start,
        "phase_range": list(d.phase_range), "v_hip_mps": d.v_hip, "contacts": list(d.contacts),
        "lambda_rows": [list(r) for r in d.lambda_rows], "t_s": d.t.tolist(), "q": d.q.tolist(),
        "v": d.v.tolist(), "a": d.a.tolist(), "u_nm": d.u.tolist(), "lambda_n": d.lam.tolist(),
        "exit_impulse": impulse,
    }


class _Fields:
    """A JSON object being read; every error names the file and the key path."""

    def __init__(self, obj, where: str, source: str):
        self.where, self.source = where, source
        if not isinstance(obj, dict):
            self.fail(f"{where or 'the document'} must be a JSON object, got {type(obj).__name__}")
        self.obj = obj

    def fail(self, message: str):
        raise GaitFileError(f"gait file {self.source}: {message}")

    def at(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def raw(self, key: str):
        if key not in self.obj:
            self.fail(f"missing key {self.at(key)!r}")
        return self.obj[key]

    def object(self, key: str) -> _Fields:
        return _Fields(self.raw(key), self.at(key), self.source)

    def string(self, key: str) -> str:
        value = self.raw(key)
        if not isinstance(value, str):
            self.fail(f"{self.at(key)!r} must be a string, got {value!r}")
        return value

    def number(self, key: str, optional: bool = False) -> float | None:
        value = self.raw(key)
        if value is None and optional:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(f"{self.at(key)!r} must be a number, got {value!r}")
        if not math.isfinite(value):
            self.fail(f"{self.at(key)!r} is not finite ({value})")
        return float(value)

    def sha256(self, key: str) -> str:
        value = self.string(key)
        if not re.fullmatch("[0-9a-f]{64}", value):
            self.fail(f"{self.at(key)!r} must be a sha256 digest (64 lower-case hex digits), got {value!r}")
        return value

    def boolean(self, key: str) -> bool:
        value = self.raw(key)
        if not isinstance(value, bool):
            self.fail(f"{self.at(key)!r} must be true or false, got {value!r}")
        return value

    def strings(self, key: str) -> tuple[str, ...]:
        value = self.raw(key)
        if not isinstance(value, list) or not all(isinstance(s, str) for s in value):
            self.fail(f"{self.at(key)!r} must be a list of strings")
        return tuple(value)

    def rows(self, key: str) -> tuple[tuple[str, str], ...]:
        value = self.raw(key)
        if not isinstance(value, list) or not all(
                isinstance(r, list) and len(r) == 2 and all(isinstance(s, str) for s in r) for r in value):
            self.fail(f"{self.at(key)!r} must be a list of [point, axis] pairs")
        return tuple(tuple(r) for r in value)

    def array(self, key: str, shape: tuple[int, ...]) -> np.ndarray:
        """A finite float array of exactly ``shape``."""
        raw = self.raw(key)
        try:
            value = np.array(raw, dtype=float)
        except (TypeError, ValueError):
            self.fail(f"{self.at(key)!r} is not a numeric array of shape {shape}")
        if value.shape != shape:
            self.fail(f"{self.at(key)!r} has shape {value.shape}, expected {shape}")
        bad = np.argwhere(~np.isfinite(value))
        if bad.size:
            self.fail(f"{self.at(key)!r} has a non-finite value (NaN or infinity) at index {bad[0].tolist()}")
        return value


def _from_document(doc: _Fields) -> Gait:
    """Validate the document and build the gait."""
    if doc.raw("format") != FORMAT:
        doc.fail(f"format is {doc.raw('format')!r}, expected {FORMAT!r}")
    if type(doc.raw("version")) is not int or doc.raw("version") != VERSION:
        doc.fail(f"version {doc.raw('version')!r} is not supported; this hzd-drake reads version {VERSION}")
    if doc.raw("units") != UNITS:
        doc.fail(f"units {doc.raw('units')!r} differ from {UNITS!r}")
    if doc.strings("joints") != hd.JOINTS:
        doc.fail(f"joints {list(doc.strings('joints'))} differ from {list(hd.JOINTS)}")
    options = _options(doc.object("options"))
    solver = doc.object("solver")
    iterations = solver.number("iterations", optional=True)
    if iterations is not None and not (iterations >= 0 and iterations == int(iterations)):
        doc.fail(f"'solver.iterations' must be a non-negative integer or null, got {iterations}")
    if doc.number("max_constraint_violation") < 0:
        doc.fail(f"'max_constraint_violation' must be ≥ 0, got {doc.number('max_constraint_violation')}")
    coordinates, actuators = doc.strings("coordinates"), doc.strings("actuators")
    if sorted(coordinates) != sorted(c.paper for c in COORDINATES):
        doc.fail(f"coordinates {list(coordinates)} are not the model's {[c.paper for c in COORDINATES]}")
    cycle = doc.strings("cycle")
    if list(cycle) != six_domain_walk().cycle():
        doc.fail(f"cycle {list(cycle)} is not the six-domain walk {six_domain_walk().cycle()}")
    alpha = doc.object("alpha")
    domains_doc, domains = doc.object("domains"), {}
    for name in cycle:
        domains[name] = _domain(domains_doc.object(name), name, options.nodes, len(coordinates), len(actuators))
    _check_times(doc, domains)
    segment_alpha = {name: alpha.array(name, (len(hd.JOINTS), options.degree + 1)) for name in hd.SEGMENTS}
    angles = [coordinates.index(c) for c in ANGLE_COORDINATES]
    _check_radians(doc, {f"alpha.{name}": a for name, a in segment_alpha.items()}
                   | {f"domains.{d.name}.q": d.q[:, angles] for d in domains.values()})
    return Gait(
        subject=_subject(doc.object("subject")), model_sha256=doc.sha256("model_sha256"),
        human_data=_human_data(doc.object("human_data")), options=options,
        solver=solver.string("name"), status=solver.string("status"), success=solver.boolean("success"),
        iterations=None if iterations is None else int(iterations), solve_time_s=solver.number("solve_time_s"),
        cost=solver.number("cost"), max_constraint_violation=doc.number("max_constraint_violation"),
        coordinates=coordinates, actuators=actuators, segment_alpha=segment_alpha, domains=domains,
    )


def _check_radians(doc: _Fields, arrays: dict[str, np.ndarray]) -> None:
    """Joint angles of a walking gait stay well inside ±π; beyond that they are not radians."""
    for key, values in arrays.items():
        peak = float(np.max(np.abs(values)))
        if peak > math.pi:
            doc.fail(f"{key!r} has an angle of magnitude {peak:.4g}, more than π: angles must be in radians "
                     "(degrees?)")


def _subject(doc: _Fields) -> Subject:
    try:
        return Subject(doc.number("height_m"), doc.number("mass_kg"), doc.string("sex"),
                       doc.string("anthropometry"), doc.string("name"))
    except SubjectError as error:
        doc.fail(f"invalid subject: {error}")


def _human_data(doc: _Fields) -> HumanDataSource:
    kind = doc.string("kind")
    if kind not in ("shipped", "file"):
        doc.fail(f"'human_data.kind' must be 'shipped' or 'file', got {kind!r}")
    path = doc.string("path") if kind == "file" else None
    if kind == "shipped" and doc.string("name") not in hd.SHIPPED_FILES:
        doc.fail(f"'human_data.name' {doc.string('name')!r} is not a shipped data set {sorted(hd.SHIPPED_FILES)}")
    return HumanDataSource(kind, doc.string("name"), doc.sha256("sha256"), path)


def _options(doc: _Fields) -> GaitOptions:
    names = [f.name for f in dataclasses.fields(GaitOptions)]
    unknown = sorted(set(doc.obj) - set(names))
    if unknown:
        doc.fail(f"unknown option(s) {unknown} in 'options'")
    for integer in ("intervals", "degree"):
        if not isinstance(doc.raw(integer), int) or isinstance(doc.raw(integer), bool) or doc.raw(integer) < 1:
            doc.fail(f"'options.{integer}' must be a positive integer, got {doc.raw(integer)!r}")
    special = {"intervals": doc.raw("intervals"), "degree": doc.raw("degree"),
               "stride_time_s": doc.number("stride_time_s", optional=True),
               # absent from the files written before it existed: free, as they were solved
               "max_torque_jump_nm": doc.number("max_torque_jump_nm", optional=True)
               if "max_torque_jump_nm" in doc.obj else None}
    for name in ("duration_bounds", "period_bounds"):
        bounds = doc.array(name, (2,))
        if not 0 < bounds[0] < bounds[1]:
            doc.fail(f"'options.{name}' must be increasing and > 0, got {bounds.tolist()}")
        special[name] = (float(bounds[0]), float(bounds[1]))
    numbers = {name: doc.number(name) for name in names if name not in special}
    for name, value in numbers.items():
        if value < 0:
            doc.fail(f"'options.{name}' must be ≥ 0, got {value}")
    if special["stride_time_s"] is not None and special["stride_time_s"] <= 0:
        doc.fail(f"'options.stride_time_s' must be > 0 or null, got {special['stride_time_s']}")
    if special["max_torque_jump_nm"] is not None and special["max_torque_jump_nm"] <= 0:
        doc.fail(f"'options.max_torque_jump_nm' must be > 0 or null, got {special['max_torque_jump_nm']}")
    return GaitOptions(**special, **numbers)


TAU_TOLERANCE = 1e-6
"""How far a domain's τ range may leave [0, 1]: the NLP holds τ's bounds to its constraint
tolerance, and a state-based τ at the first node is computed from the node's state."""


def _domain(doc: _Fields, name: str, nodes: int, n: int, nu: int) -> DomainTrajectory:
    segment, _ = hd.domain_segment(name)
    if doc.string("segment") != segment.name:
        doc.fail(f"'{doc.where}.segment' is {doc.string('segment')!r}, expected {segment.name!r}")
    tau_range = tuple(float(x) for x in doc.array("tau_range", (2,)))
    if not -TAU_TOLERANCE <= tau_range[0] < tau_range[1] <= 1.0 + TAU_TOLERANCE:
        doc.fail(f"'{doc.where}.tau_range' must be an increasing part of [0, 1], got {list(tau_range)}")
    duration = doc.number("duration_s")
    if duration <= 0:
        doc.fail(f"'{doc.where}.duration_s' must be positive, got {duration}")
    phase_range = tuple(doc.array("phase_range", (2,)))
    if not phase_range[0] < phase_range[1]:
        doc.fail(f"'{doc.where}.phase_range' must increase, got {list(phase_range)}")
    v_hip = doc.number("v_hip_mps", optional=True)
    if (v_hip is None) == bool(output_names(name)[0]):
        doc.fail(f"'{doc.where}.v_hip_mps' must be {'a number' if output_names(name)[0] else 'null'}")
    rows = doc.rows("lambda_rows")
    walk = six_domain_walk()
    contacts, edge = doc.strings("contacts"), walk.outgoing(name)
    if contacts != walk.domain(name).contacts:
        doc.fail(f"'{doc.where}.contacts' is {list(contacts)}, the six-domain walk's {name} has "
                 f"{list(walk.domain(name).contacts)}")
    impulse = doc.raw("exit_impulse")
    if (impulse is None) != (edge.reset == "identity"):
        doc.fail(f"'{doc.where}.exit_impulse' must be {'null' if edge.reset == 'identity' else 'an object'}: "
                 f"the reset {name} -> {edge.target} is {edge.reset!r}")
    into, impulse_rows, impulse_value = None, (), None
    if impulse is not None:
        impulse = doc.object("exit_impulse")
        into, impulse_rows = impulse.string("into"), impulse.rows("rows")
        if into != edge.target:
            doc.fail(f"'{doc.where}.exit_impulse.into' is {into!r}, the walk goes from {name} to {edge.target!r}")
        impulse_value = impulse.array("value_ns", (len(impulse_rows),))
    return DomainTrajectory(
        name=name, segment=segment.name, contacts=contacts, lambda_rows=rows, duration=duration,
        start=doc.number("start_s"), phase_range=phase_range, tau_range=tau_range, v_hip=v_hip,
        t=doc.array("t_s", (nodes,)), q=doc.array("q", (nodes, n)), v=doc.array("v", (nodes, n)),
        a=doc.array("a", (nodes, n)), u=doc.array("u_nm", (nodes, nu)), lam=doc.array("lambda_n", (nodes, len(rows))),
        impulse_into=into, impulse_rows=impulse_rows, impulse=impulse_value,
    )


def _check_times(doc: _Fields, domains: dict[str, DomainTrajectory]) -> None:
    """Node times, entry times and time-based phase ranges must agree with the durations (they
    are stored for the reader; the optimization's variables are the durations)."""
    start = 0.0
    for d in domains.values():
        nodes = np.linspace(0.0, 1.0, len(d.t)) * d.duration
        if not np.allclose(d.t, nodes, rtol=1e-12, atol=1e-12):
            doc.fail(f"'domains.{d.name}.t_s' are not the {len(d.t)} evenly spaced node times over "
                     f"duration_s = {d.duration}")
        if not math.isclose(d.start, start, rel_tol=1e-12, abs_tol=1e-12):
            doc.fail(f"'domains.{d.name}.start_s' is {d.start}, the durations before it sum to {start}")
        if d.name in TIME_PHASE_DOMAINS and not np.allclose(d.phase_range, (start, start + d.duration),
                                                            rtol=1e-12, atol=1e-12):
            doc.fail(f"'domains.{d.name}.phase_range' of a time-based phase must be (start_s, start_s + duration_s)")
        start += d.duration


# --------------------------------------------------------------------------- shipped gaits


def shipped_gait_path(subject_number: int) -> Path:
    """``hzd_drake/data/gaits/subject{N}.json``, the shipped gait of reference subject N."""
    reference_subject(subject_number)  # refuses an unknown subject
    return Path(str(resources.files("hzd_drake").joinpath("data"))) / "gaits" / f"subject{subject_number}.json"


def load_shipped_gait(subject_number: int) -> Gait:
    """The shipped gait of reference subject N, checked against that subject's model."""
    path = shipped_gait_path(subject_number)
    if not path.exists():
        raise GaitFileError(f"no shipped gait for subject {subject_number} yet: {path} does not exist; "
                            f"create it with `hzd-drake optimize --subject {subject_number} --out {path}`")
    return Gait.load(path, subject=reference_subject(subject_number))
