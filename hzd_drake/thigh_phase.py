"""The prosthesis's phase from its thigh IMU: where in the gait's cycle the wearer's thigh is.

Not the paper's phase. The paper reads the domain from the foot contacts (``domain_tracker``),
and on the simulated walker that phase enters rhl and lhs ~0.2 s before the wearer: under the QP
the prosthesis heel lifts early, and the contralateral events come from load thresholds
(docs/findings.md §6). The thigh is the wearer's own segment, and its pitch and pitch rate trace
one loop per stride whatever the foot does; continuous phase estimates of this kind drive powered
prostheses (Quintero et al., IEEE T-RO 2018, from the thigh angle and its integral).

Estimator. The gait gives the socket's pitch P(t) and pitch rate R(t) over one stride (dense
``Gait.sample``, periodic cubic splines). Each tick the gait time t̂ advances at the rate r̂ and
takes a damped Gauss–Newton step toward the measured (P_m, R_m):

    e = [P_m − P(t̂), z (R_m − r̂ R(t̂))],   g = [P'(t̂), z r̂ R'(t̂)],   Δ = gᵀe / (gᵀg + λ),
    t̂ ← t̂ + min(1, k·dt) clip(Δ, ±max_step),   r̂ ← clip(r̂ + k_r Δ dt, rate_bounds),

with z = range(P) / range(R) weighting the rate as an angle. Where the loop is flat (the thigh
still before heel strike) g is small and t̂ dead-reckons; a NaN sample dead-reckons too. The rate
term matters because a wearer walks slower or faster than the gait, and its thigh rate scales with
its pace (subject 1's wearer's clock ran at 0.92–1.08).

Lock. Where the start is known (the closed loop starts on the gait at rhs, as the station's
trackers do) the tracker starts locked there; one tick of offset at that start fell subject 1
(findings §6). Otherwise the lock is acquired globally (the nearest point of the whole loop), so
the walk may start anywhere, once two consecutive finite samples agree on it to
``acquire_window_s``: a single sample may be a placeholder (the LCM hardware stub's decoded IMU is
zeros until its first message, and a lock on it was 0.75 s of gait time off, out of reach of the
local step). The lock is not revisited: re-acquiring whenever another part of the loop fitted
better (tried) fired on subject 1's irregular thigh and under a 2° IMU bias, and made both walks
worse.

Output: the gait's domain at t̂ extrapolated to the time the port is read plus half an IMU
period (the mean age of a zero-order-hold sample). Without the extrapolation the controller reads
the estimate one tick late, and the device's phase walked away from the wearer's by ~15 ms a
stride (findings §6).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem
from scipy.interpolate import CubicSpline

from hzd_drake import ports
from hzd_drake.controllers.gait import has_nodes
from hzd_drake.controllers.gait_signals import SocketKinematics
from hzd_drake.model import Model
from hzd_drake.sensors import ThighPhaseConfig

THIGH_PHASE = "thigh_phase"
"""[t̂, r̂, locked]: the estimated gait time (s, within the stride, extrapolated to the read),
the pace estimate, and 1 once the lock is acquired (0 before: t̂ then holds its start, 0)."""
SAMPLE_S = 0.002  # spacing of the gait samples behind the splines


class ThighLoop:
    """The gait's socket (pitch, pitch rate) over one stride, as periodic splines of gait time."""

    def __init__(self, full: Model, sub: Model, gait):
        if not has_nodes(gait):
            raise ValueError("the thigh phase needs a gait with node trajectories (an optimized gait file)")
        self.period = gait.period
        t = np.linspace(0.0, self.period, max(int(round(self.period / SAMPLE_S)), 8) + 1)
        kinematics, pitch = SocketKinematics(full, sub), sub.index("qbar_pitch")
        samples = []
        for time in t[:-1]:
            q, v, _, _ = gait.sample(time)
            q_bar, v_bar, _ = kinematics(q, v, np.zeros_like(v))
            samples.append((q_bar[pitch], v_bar[pitch]))
        samples.append(samples[0])  # periodic: the stride's end is its start
        P, R = np.array(samples).T
        self.pitch = CubicSpline(t, P, bc_type="periodic")
        self.rate = CubicSpline(t, R, bc_type="periodic")
        self.z = float(np.ptp(P) / np.ptp(R))  # s: a pitch rate, weighted as an angle
        self._grid, self._P, self._R = t[:-1], P[:-1], R[:-1]

    def nearest(self, pitch: float, rate: float) -> float:
        """The gait time whose (P, R) is nearest the measurement, over the whole stride."""
        d = (self._P - pitch) ** 2 + (self.z * (self._R - rate)) ** 2
        return float(self._grid[int(np.argmin(d))])

    def wrapped(self, dt: float) -> float:
        """A time difference on the stride's circle, in [−period/2, period/2)."""
        return (dt + self.period / 2) % self.period - self.period / 2


class ThighPhase:
    """The estimator of the module docstring as a plain object: ``step`` per tick, ``now``
    to read. State: (t̂, r̂, locked, the last sample's nearest time while unlocked or NaN)."""

    def __init__(self, loop: ThighLoop, config: ThighPhaseConfig):
        self.loop, self.config = loop, config

    def step(self, state, pitch: float, rate: float, dt: float) -> tuple[float, float, bool, float]:
        t, r, locked, candidate = float(state[0]), float(state[1]), bool(state[2]), float(state[3])
        loop, c = self.loop, self.config
        if not (np.isfinite(pitch) and np.isfinite(rate)):
            return ((t + r * dt) % loop.period, r, True, np.nan) if locked else (t, r, False, np.nan)
        if not locked:
            nearest = loop.nearest(pitch, rate)
            if np.isfinite(candidate) and abs(loop.wrapped(nearest - candidate - dt)) <= c.acquire_window_s:
                return nearest, 1.0, True, np.nan
            return t, r, False, nearest
        t = (t + r * dt) % loop.period
        e = np.array([pitch - loop.pitch(t), loop.z * (rate - r * loop.rate(t))])
        g = np.array([loop.pitch(t, 1), loop.z * r * loop.rate(t, 1)])
        delta = float(np.clip(g @ e / (g @ g + c.regularization), -c.max_step_s, c.max_step_s))
        t = (t + min(1.0, c.gain_per_s * dt) * delta) % loop.period
        r = float(np.clip(r + c.rate_gain_per_s2 * delta * dt, *c.rate_bounds))
        return t, r, True, np.nan

    def now(self, state, elapsed: float, sample_age: float) -> float:
        """t̂ extrapolated by ``elapsed`` since the last step plus the sample's age."""
        return (float(state[0]) + float(state[1]) * (elapsed + sample_age)) % self.loop.period


class ThighPhaseTracker(LeafSystem):
    """:class:`ThighPhase` as a periodic discrete update every ``period_s`` (the controller's),
    locked from the start at ``initial_phase_s`` when the walk's start on the gait is known (as the
    station's trackers start in their ``initial_domain``), acquiring from the samples if None.

    Input ``thigh_imu`` (``ports.IMU``). Outputs ``prosthesis_domain`` (the gait's domain at the
    extrapolated t̂; ``ports.DOMAIN``) and ``thigh_phase`` (:data:`THIGH_PHASE`)."""

    def __init__(self, full: Model, sub: Model, gait, config: ThighPhaseConfig, period_s: float,
                 imu_period_s: float, initial_phase_s: float | None = None):
        super().__init__()
        self.gait, self.period, self.sample_age = gait, float(period_s), 0.5 * float(imu_period_s)
        self.estimator = ThighPhase(ThighLoop(full, sub, gait), config)
        self._imu = self.DeclareVectorInputPort(ports.IMU, ports.IMU_SIZE)
        # The state is the estimate at the last tick t_k: locked, it starts one tick before t = 0.
        start = ([0.0, 1.0, 0.0, np.nan, 0.0] if initial_phase_s is None else
                 [(float(initial_phase_s) - self.period) % gait.period, 1.0, 1.0, np.nan, -self.period])
        self._state = self.DeclareDiscreteState(np.array(start))  # step's state, t_k
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareVectorOutputPort(ports.DOMAIN, 1, self._domain, {self.time_ticket(), self.all_state_ticket()})
        self.DeclareVectorOutputPort(THIGH_PHASE, 3, self._phase, {self.time_ticket(), self.all_state_ticket()})

    def _update(self, context, discrete_state):
        state = context.get_discrete_state(self._state).get_value()
        imu = self._imu.Eval(context)
        step = self.estimator.step(state[:4], imu[0], imu[1], self.period)
        discrete_state.get_mutable_vector(self._state).SetFromVector([*step, context.get_time()])
        return EventStatus.Succeeded()

    def _now(self, context) -> float:
        state = context.get_discrete_state(self._state).get_value()
        return self.estimator.now(state, context.get_time() - state[4], self.sample_age)

    def _domain(self, context, output):
        output.SetFromVector([float(ports.DOMAIN_NAMES.index(self.gait.domain_at(self._now(context))))])

    def _phase(self, context, output):
        state = context.get_discrete_state(self._state).get_value()
        output.SetFromVector([self._now(context), state[1], state[2]])
