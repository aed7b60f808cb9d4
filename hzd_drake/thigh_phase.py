"""The prosthesis's phase from its thigh IMU: where in the gait's cycle the wearer's thigh is.

Not the paper's phase. The paper reads the domain from the foot contacts (``domain_tracker``),
and on the simulated walker that phase runs a quarter of a second ahead of the wearer: under the
QP the prosthesis heel lifts early, and the contralateral events come from load thresholds
(docs/findings.md §6). The thigh is the wearer's own segment, and its pitch and pitch rate trace
one loop per stride whatever the foot does; continuous phase estimates of this kind drive powered
prostheses (Quintero et al., IEEE T-RO 2018, from the thigh angle and its integral).

Estimator. The gait gives the socket's pitch P(t) and pitch rate R(t) over one stride (dense
``Gait.sample``, periodic cubic splines). Each tick the gait time t̂ advances at the rate r̂ and
takes a damped Gauss–Newton step toward the measured (P_m, R_m):

    e = [P_m − P(t̂), z (R_m − r̂ R(t̂))],   g = [P'(t̂), z r̂ R'(t̂)],   Δ = gᵀe / (gᵀg + λ),
    t̂ ← t̂ + min(1, k·dt) clip(Δ, ±max_step),   r̂ ← clip(r̂ + k_r Δ dt, rate_bounds),

with z = range(P) / range(R) weighting the rate as an angle. Where the loop is flat (the thigh
still before heel strike) g is small and t̂ dead-reckons; a NaN sample dead-reckons too. The
first finite sample acquires t̂ globally (the nearest point of the whole loop), so the walk may
start anywhere. A lock is lost when, for ``relock_ticks`` ticks in a row, a point of the loop
more than ``RELOCK_DISTANCE_S`` away fits the sample ``relock_ratio`` times better than t̂
does (a start on a placeholder sample, a glitch): the next sample acquires again. The rate term matters because a wearer walks slower or faster than the gait, and
its thigh rate scales with its pace (subject 1's wearer's clock ran at 0.92–1.08).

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
from hzd_drake.controllers.gait_signals import SocketKinematics
from hzd_drake.model import Model
from hzd_drake.sensors import ThighPhaseConfig

THIGH_PHASE = "thigh_phase"
"""[t̂, r̂, n]: the estimated gait time (s, within the stride, extrapolated to the read), the
pace estimate, and the number of acquisitions so far (1 after the first; more: lost locks)."""
SAMPLE_S = 0.002  # spacing of the gait samples behind the splines
RELOCK_DISTANCE_S = 0.1  # "elsewhere on the loop": farther than a few ticks' steps reach


class ThighLoop:
    """The gait's socket (pitch, pitch rate) over one stride, as periodic splines of gait time."""

    def __init__(self, full: Model, sub: Model, gait):
        if not hasattr(gait, "sample"):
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

    def nearest(self, pitch: float, rate: float) -> tuple[float, float]:
        """The gait time whose (P, R) is nearest the measurement over the whole stride, and that
        distance (rad)."""
        d = (self._P - pitch) ** 2 + (self.z * (self._R - rate)) ** 2
        k = int(np.argmin(d))
        return float(self._grid[k]), float(np.sqrt(d[k]))


class ThighPhase:
    """The estimator of the module docstring as a plain object: ``step`` per tick, ``now``
    to read."""

    def __init__(self, loop: ThighLoop, config: ThighPhaseConfig):
        self.loop, self.config = loop, config

    def step(self, state, pitch: float, rate: float, dt: float) -> tuple[float, float, bool, int, int]:
        """One tick from ``state``: (t̂, r̂, locked, ticks in a row the lock has looked lost,
        acquisitions so far)."""
        t, r, locked, off, acquisitions = float(state[0]), float(state[1]), bool(state[2]), int(state[3]), int(state[4])
        loop, c = self.loop, self.config
        if not (np.isfinite(pitch) and np.isfinite(rate)):
            return (t + r * dt) % loop.period if locked else t, r, locked, off, acquisitions
        if not locked or off >= c.relock_ticks:
            return loop.nearest(pitch, rate)[0], 1.0, True, 0, acquisitions + 1
        t = (t + r * dt) % loop.period
        e = np.array([pitch - loop.pitch(t), loop.z * (rate - r * loop.rate(t))])
        elsewhere, distance = loop.nearest(pitch, rate)
        far = abs((elsewhere - t + loop.period / 2) % loop.period - loop.period / 2) > RELOCK_DISTANCE_S
        lost = far and distance < c.relock_ratio * np.hypot(*e)
        g = np.array([loop.pitch(t, 1), loop.z * r * loop.rate(t, 1)])
        delta = float(np.clip(g @ e / (g @ g + c.regularization), -c.max_step_s, c.max_step_s))
        t = (t + min(1.0, c.gain_per_s * dt) * delta) % loop.period
        r = float(np.clip(r + c.rate_gain_per_s2 * delta * dt, *c.rate_bounds))
        return t, r, True, off + 1 if lost else 0, acquisitions

    def now(self, state, elapsed: float, sample_age: float) -> float:
        """t̂ extrapolated by ``elapsed`` since the last step plus the sample's age."""
        return (float(state[0]) + float(state[1]) * (elapsed + sample_age)) % self.loop.period


class ThighPhaseTracker(LeafSystem):
    """:class:`ThighPhase` as a periodic discrete update every ``period_s`` (the controller's).

    Input ``thigh_imu`` (``ports.IMU``). Outputs ``prosthesis_domain`` (the gait's domain at the
    extrapolated t̂; ``ports.DOMAIN``) and ``thigh_phase`` (:data:`THIGH_PHASE`)."""

    def __init__(self, full: Model, sub: Model, gait, config: ThighPhaseConfig, period_s: float,
                 imu_period_s: float):
        super().__init__()
        self.gait, self.period, self.sample_age = gait, float(period_s), 0.5 * float(imu_period_s)
        self.estimator = ThighPhase(ThighLoop(full, sub, gait), config)
        self._imu = self.DeclareVectorInputPort(ports.IMU, ports.IMU_SIZE)
        self._state = self.DeclareDiscreteState(np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]))  # step's state, t_k
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareVectorOutputPort(ports.DOMAIN, 1, self._domain, {self.time_ticket(), self.all_state_ticket()})
        self.DeclareVectorOutputPort(THIGH_PHASE, 3, self._phase, {self.time_ticket(), self.all_state_ticket()})

    def _update(self, context, discrete_state):
        state = context.get_discrete_state(self._state).get_value()
        imu = self._imu.Eval(context)
        step = self.estimator.step(state[:5], imu[0], imu[1], self.period)
        discrete_state.get_mutable_vector(self._state).SetFromVector([*step, context.get_time()])
        return EventStatus.Succeeded()

    def _now(self, context) -> float:
        state = context.get_discrete_state(self._state).get_value()
        return self.estimator.now(state, context.get_time() - state[5], self.sample_age)

    def _domain(self, context, output):
        output.SetFromVector([float(ports.DOMAIN_NAMES.index(self.gait.domain_at(self._now(context))))])

    def _phase(self, context, output):
        state = context.get_discrete_state(self._state).get_value()
        output.SetFromVector([self._now(context), state[1], state[4]])
