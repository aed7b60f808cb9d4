"""Sensor models of the AMPRO3 prosthesis (paper §V) as discrete-time Systems, and the one
configuration file of the stations (``config/sensors.yaml``).

Each sensor samples the plant at its own period (a periodic discrete update; the first sample
at initialization), holds the reading between samples, and also outputs the noise-free,
lag-free quantity on ``truth`` for logging. Noise is a pure function of (seed, sample index),
so a run is reproducible whatever the Simulator does in between.

What each one measures (``hzd_drake.ports`` layouts):

* encoders: θ_pk, θ_pa quantized to the joint-side count; the rate as the drive reports it —
  the difference of two quantized positions over one drive period.
* thigh IMU: pitch, pitch rate and (v_x, v_z) of the socket frame q̄_B (paper §II: the base
  coordinates of the prosthesis subsystem "are measured by an IMU"), plus bias and noise. The
  IMU sits on the iWalk; the socket weld gives it the socket's orientation (with a compliant
  socket it reads the socket link, below the bushing: the subsystem's base).
* load cell: F_f of eq. (2), the weld's reaction force in the load-cell (socket) frame (the
  bushing's force on a compliant socket, ``SocketConfig``).
* insole: F_gz, M_gy on the prosthesis foot, measured inside the shoe above the ground spring
  (§II) — the force the foot receives through the ``right_ground_spring`` joint — with a
  moving average over N scans (the AMPRO3 pipeline's lag).
"""

import functools
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.systems.framework import LeafSystem

from hzd_drake import ports
from hzd_drake.model import SOCKET_JOINT, Model
from hzd_drake.yaml_config import load_strict

CONFIG_PATH = Path(__file__).parent / "config" / "sensors.yaml"
INSOLE_JOINT = "right_ground_spring"
"""The shoe's spring joint: its parent frame on the prosthesis foot is the insole point,
directly under the ankle axis; the force through it is what the insole feels."""


# -- configuration ----------------------------------------------------------------------------
@dataclass
class EncoderConfig:
    counts_per_rev: float = 400000.0
    period_s: float = 0.001


@dataclass
class ImuConfig:
    period_s: float = 0.004
    pitch_noise_rad: float = 0.0
    pitch_rate_noise_rad_s: float = 0.0
    velocity_noise_m_s: float = 0.0
    pitch_bias_rad: float = 0.0
    pitch_rate_bias_rad_s: float = 0.0
    seed: int = 11


@dataclass
class LoadCellConfig:
    period_s: float = 0.001
    force_noise_n: float = 0.0
    moment_noise_nm: float = 0.0
    seed: int = 12


@dataclass
class InsoleConfig:
    scan_period_s: float = 0.002
    average_scans: int = 1
    force_noise_n: float = 0.0
    moment_noise_nm: float = 0.0
    seed: int = 13


@dataclass
class ProsthesisTrackerConfig:
    period_s: float = 1.0 / 111.0
    on_n: float = 60.0
    off_n: float = 25.0
    unload_fraction: float = 0.6
    lts_fraction: float = 0.19
    nominal_stride_s: float = 1.1
    debounce_s: float = 0.009
    min_dwell_s: float = 0.03


@dataclass
class TrueTrackerConfig:
    period_s: float = 0.001
    on_n: float = 10.0
    off_n: float = 2.0
    debounce_s: float = 0.003
    min_dwell_s: float = 0.01


@dataclass
class ThighPhaseConfig:
    """The device's phase from its thigh IMU (``thigh_phase``; not the paper's, which reads the
    foot contacts): Gauss–Newton gain, rate-estimate gain, step bound, regularization, rate
    bounds, and how closely two samples must agree to acquire the lock."""

    gain_per_s: float = 3.0
    rate_gain_per_s2: float = 1.0
    max_step_s: float = 0.05
    regularization: float = 0.01
    rate_bounds: list[float] = field(default_factory=lambda: [0.7, 1.3])
    acquire_window_s: float = 0.05


@dataclass
class SafetyConfig:
    period_s: float = 0.001
    missed_messages: float = 2.0
    torque_limit_nm: list[float] = field(default_factory=lambda: [140.0, 160.0])
    slew_nm_per_s: float = 5000.0
    fault_damping_nm_s_per_rad: float = 2.0
    max_abs_rate_rad_s: float = 40.0


@dataclass
class SocketConfig:
    """The wearer–device interface as a planar bushing between thigh and socket link
    (``Model(socket=...)``); zero stiffness welds them, as the gait's exact model does."""

    stiffness_n_per_m: float = 0.0
    damping_n_s_per_m: float = 0.0
    stiffness_nm_per_rad: float = 0.0
    damping_nm_s_per_rad: float = 0.0

    @property
    def compliant(self) -> bool:
        return self.stiffness_n_per_m > 0 or self.stiffness_nm_per_rad > 0


@dataclass
class StationConfig:
    """All station parameters; ``config/sensors.yaml`` holds the values and their sources."""

    encoders: EncoderConfig = field(default_factory=EncoderConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    load_cell: LoadCellConfig = field(default_factory=LoadCellConfig)
    insole: InsoleConfig = field(default_factory=InsoleConfig)
    prosthesis_tracker: ProsthesisTrackerConfig = field(default_factory=ProsthesisTrackerConfig)
    true_tracker: TrueTrackerConfig = field(default_factory=TrueTrackerConfig)
    thigh_phase: ThighPhaseConfig = field(default_factory=ThighPhaseConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    socket: SocketConfig = field(default_factory=SocketConfig)


def load_config(path: Path | str = CONFIG_PATH) -> StationConfig:
    """The station configuration from a YAML file: every key required, unknown keys refused,
    values range-checked by :func:`check_config` (``yaml_config.ConfigError`` else)."""
    return load_strict(StationConfig, path, validate=check_config)


_POSITIVE = {"counts_per_rev", "period_s", "scan_period_s", "nominal_stride_s", "missed_messages", "slew_nm_per_s",
             "max_abs_rate_rad_s", "gain_per_s", "max_step_s", "regularization", "acquire_window_s"}
_SIGNED = {"pitch_bias_rad", "pitch_rate_bias_rad_s"}
_FRACTIONS = {"unload_fraction", "lts_fraction"}


def check_config(config: StationConfig) -> None:
    """ValueError naming ``section.key`` for a value no station can run with: periods, rates,
    gains and limits > 0, rate bounds around 1, fractions in (0, 1), ``average_scans`` ≥ 1,
    biases finite, everything else (noise, thresholds, times, seeds) ≥ 0, and each tracker's
    ``off_n`` < ``on_n``."""
    for section in fields(config):
        values = getattr(config, section.name)
        for f in fields(values):
            key, x = f"{section.name}.{f.name}", getattr(values, f.name)
            if f.name == "torque_limit_nm":
                if len(x) != 2 or not all(limit > 0 for limit in x):
                    raise ValueError(f"{key} must be two limits > 0 (knee, ankle), got {x}")
            elif f.name == "rate_bounds":
                if len(x) != 2 or not 0 < x[0] <= 1 <= x[1]:
                    raise ValueError(f"{key} must be [low, high] with 0 < low ≤ 1 ≤ high, got {x}")
            elif f.name in _SIGNED:
                if not np.isfinite(x):
                    raise ValueError(f"{key} must be finite, got {x}")
            elif f.name in _POSITIVE and not x > 0:
                raise ValueError(f"{key} must be > 0, got {x}")
            elif f.name in _FRACTIONS and not 0 < x < 1:
                raise ValueError(f"{key} must be between 0 and 1, got {x}")
            elif f.name == "average_scans" and not x >= 1:
                raise ValueError(f"{key} must be at least 1, got {x}")
            elif not x >= 0:
                raise ValueError(f"{key} must be ≥ 0, got {x}")
    socket = config.socket
    if socket.compliant and not (socket.stiffness_n_per_m > 0 and socket.stiffness_nm_per_rad > 0):
        raise ValueError("socket: a compliant socket needs both stiffnesses > 0 (one of them 0 leaves it free)")
    for name in ("prosthesis_tracker", "true_tracker"):
        tracker = getattr(config, name)
        if not tracker.off_n < tracker.on_n:
            raise ValueError(f"{name}.off_n ({tracker.off_n}) must be below {name}.on_n ({tracker.on_n})")


def noiseless(config: StationConfig) -> StationConfig:
    """The same rates and filters without noise or bias: for checks against exact values."""
    return replace(
        config,
        imu=replace(config.imu, pitch_noise_rad=0.0, pitch_rate_noise_rad_s=0.0, velocity_noise_m_s=0.0,
                    pitch_bias_rad=0.0, pitch_rate_bias_rad_s=0.0),
        load_cell=replace(config.load_cell, force_noise_n=0.0, moment_noise_nm=0.0),
        insole=replace(config.insole, force_noise_n=0.0, moment_noise_nm=0.0),
    )


_NOISE_BLOCK = 1024


@functools.lru_cache(maxsize=64)
def _standard_normals(seed: int, size: int, block: int) -> np.ndarray:
    return np.random.default_rng((seed, size, block)).standard_normal((_NOISE_BLOCK, size))


def gaussian(seed: int, sample: int, scale) -> np.ndarray:
    """Zero-mean noise of standard deviations ``scale`` for sample number ``sample``: a pure
    function of (seed, sample), drawn a block of samples at a time (one generator per sample
    cost 45 µs, 7 % of a closed-loop run)."""
    scale = np.asarray(scale, dtype=float)
    block, row = divmod(int(sample), _NOISE_BLOCK)
    return _standard_normals(int(seed), scale.size, block)[row].reshape(scale.shape) * scale


# -- truth: what each sensor would read if it were perfect ------------------------------------
def _planar(force: SpatialForce) -> np.ndarray:
    """(f_x, f_z, m) of a spatial force; m about −y, the sign of the planar pitch angles."""
    return np.array([force.translational()[0], force.translational()[2], -force.rotational()[1]])


def _joint_force(model: Model, forces: list, joint_name: str) -> SpatialForce:
    """The reaction-force port's entry for a joint (the port is indexed by JointIndex)."""
    return forces[int(model.plant.GetJointByName(joint_name).index())]


def encoder_rows(model: Model) -> np.ndarray:
    """Rows of the plant state x = (q, v) that hold [θ_pk, θ_pa, θ̇_pk, θ̇_pa]."""
    plant = model.plant
    joints = [plant.GetJointByName(n) for n in ("prosthesis_knee", "prosthesis_ankle")]
    return np.array([j.position_start() for j in joints] + [plant.num_positions() + j.velocity_start() for j in joints])


def imu_truth(model: Model, context) -> np.ndarray:
    """[pitch, pitch rate, v_x, v_z] of the socket (load-cell) frame in the world."""
    socket = model.plant.GetBodyByName("prosthesis_socket")
    pose = model.plant.EvalBodyPoseInWorld(context, socket)
    velocity = model.plant.EvalBodySpatialVelocityInWorld(context, socket)
    R = pose.rotation().matrix()
    pitch = np.arctan2(R[2, 0], R[0, 0])  # rotation about −y
    return np.array([pitch, -velocity.rotational()[1], velocity.translational()[0], velocity.translational()[2]])


def load_cell_truth(model: Model, forces: list, context=None) -> np.ndarray:
    """F_f = [f_x, f_z, m] on the socket link in its frame: the same quantity as
    ``Model.socket_reaction``, from the port value; on a compliant socket the bushing's force
    (the planar joint itself carries nothing in its plane), from the plant ``context``."""
    bushing = model.socket_bushing
    if bushing is not None:  # C is the planar joint's frame (z along its axis): re-express in the body's
        F_C_C = bushing.CalcBushingSpatialForceOnFrameC(context)
        R_BC = bushing.frameC().GetFixedPoseInBodyFrame().rotation()
        return _planar(SpatialForce(R_BC.multiply(F_C_C.rotational()), R_BC.multiply(F_C_C.translational())))
    return _planar(_joint_force(model, forces, SOCKET_JOINT))


def insole_truth(model: Model, context, forces: list) -> np.ndarray:
    """[F_gz, M_gy]: force and pitch moment the shoe sole exerts on the prosthesis foot, about
    the insole point P (the spring joint's frame on the foot), in the foot (insole) frame.

    The reaction-force port gives F on the sole at the joint's child frame Jc, expressed in Jc;
    in Drake 1.51 it is the whole force through the joint — constraint force plus the spring
    and damper along the axis (verified in tests/test_sensors.py against the sole's free body) —
    so nothing is added. The foot receives −F; shifted from Jc to P by the (axial) offset
    p_PJc: M_P = M_Jc + p_PJc × f. A pressure insole senses the normal force, so F_gz is along
    the insole normal (foot z), equal to the vertical force when the foot is flat."""
    joint = model.plant.GetJointByName(INSOLE_JOINT)
    on_sole = _joint_force(model, forces, INSOLE_JOINT)
    X_PJc = joint.frame_on_child().CalcPose(context, joint.frame_on_parent())
    f_P = -X_PJc.rotation().multiply(on_sole.translational())  # on the foot, in P
    p = X_PJc.translation()  # only the pitch (y) row of M_P: np.cross cost 0.1 ms a scan
    m_Py = -X_PJc.rotation().multiply(on_sole.rotational())[1] + p[2] * f_P[0] - p[0] * f_P[2]
    return np.array([f_P[2], -m_Py])


# -- sensor systems -----------------------------------------------------------------------------
class _SampledSensor(LeafSystem):
    """Samples ``_truth`` every ``period`` into its discrete state (``_sample`` turns truth
    into a reading); outputs the reading on ``port_name`` and the truth on ``truth``.
    Inputs: the plant ``state`` and, if ``reactions``, the plant's ``reaction_forces``."""

    def __init__(self, model: Model, port_name: str, size: int, period: float, num_state: int, reactions: bool):
        super().__init__()
        self.model = model
        self.period = period
        self._scratch = model.plant.CreateDefaultContext()
        self._state_port = self.DeclareVectorInputPort("state", model.plant.num_multibody_states())
        self._forces_port = (
            self.DeclareAbstractInputPort("reaction_forces", AbstractValue.Make([SpatialForce()]))
            if reactions else None
        )
        self._declare_reading(port_name, size, self.DeclareDiscreteState(num_state))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclareVectorOutputPort("truth", size, lambda c, out: out.SetFromVector(self.truth(c)))

    def _declare_reading(self, port_name: str, size: int, state) -> None:
        """The reading port: here the sample itself (a state output port, read in C++)."""
        self.DeclareStateOutputPort(port_name, state)

    def _plant_context(self, context):
        self.model.plant.SetPositionsAndVelocities(self._scratch, self._state_port.Eval(context))
        return self._scratch

    def _forces(self, context) -> list:
        return self._forces_port.Eval(context)

    def _sample_index(self, context) -> int:
        return int(round(context.get_time() / self.period))

    def _update(self, context, discrete_state):
        x = context.get_discrete_state_vector().CopyToVector()
        discrete_state.set_value(self._sample(context, x))

    def _initialize(self, context, discrete_state):
        discrete_state.set_value(self._first_sample(context))

    def _first_sample(self, context) -> np.ndarray:
        return self._sample(context, context.get_discrete_state_vector().CopyToVector())

    def truth(self, context) -> np.ndarray:
        raise NotImplementedError

    def _sample(self, context, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class Encoders(_SampledSensor):
    """Joint encoders read by the ELMO drives (§V): quantized angles; rate = difference of the
    last two quantized angles over the drive period (what a drive without a velocity filter
    reports; its resolution is one count per period, 2π/counts/period)."""

    def __init__(self, model: Model, config: EncoderConfig):
        self.resolution = 2 * np.pi / config.counts_per_rev
        self._rows = encoder_rows(model)
        super().__init__(model, ports.ENCODERS, ports.ENCODERS_SIZE, config.period_s, 4, reactions=False)

    def truth(self, context):
        return self._state_port.Eval(context)[self._rows]

    def _quantized(self, context) -> np.ndarray:
        return np.round(self.truth(context)[:2] / self.resolution) * self.resolution

    def _sample(self, context, x):
        angles = self._quantized(context)
        return np.concatenate([angles, (angles - x[:2]) / self.period])

    def _first_sample(self, context):
        return np.concatenate([self._quantized(context), np.zeros(2)])


class ThighImu(_SampledSensor):
    """Yost IMU on the iWalk (§V): socket-frame pitch, pitch rate, velocity + bias + noise."""

    def __init__(self, model: Model, config: ImuConfig):
        self.config = config
        c = config
        self._bias = np.array([c.pitch_bias_rad, c.pitch_rate_bias_rad_s, 0.0, 0.0])
        self._noise = np.array([c.pitch_noise_rad, c.pitch_rate_noise_rad_s, c.velocity_noise_m_s, c.velocity_noise_m_s])
        super().__init__(model, ports.IMU, ports.IMU_SIZE, c.period_s, ports.IMU_SIZE, reactions=False)

    def truth(self, context):
        return imu_truth(self.model, self._plant_context(context))

    def _sample(self, context, x):
        return self.truth(context) + self._bias + gaussian(self.config.seed, self._sample_index(context), self._noise)


class LoadCell(_SampledSensor):
    """SRI M3564F between the iWalk and the prosthesis (§V): F_f in its own frame + noise."""

    def __init__(self, model: Model, config: LoadCellConfig):
        self.config = config
        self._noise = np.array([config.force_noise_n, config.force_noise_n, config.moment_noise_nm])
        super().__init__(model, ports.LOAD_CELL, ports.LOAD_CELL_SIZE, config.period_s, ports.LOAD_CELL_SIZE,
                         reactions=True)

    def truth(self, context):
        # The plant context only for a bushing: the weld's force is on the reaction port already.
        plant_context = self._plant_context(context) if self.model.socket_bushing is not None else None
        return load_cell_truth(self.model, self._forces(context), plant_context)

    def _sample(self, context, x):
        return self.truth(context) + gaussian(self.config.seed, self._sample_index(context), self._noise)


class Insole(_SampledSensor):
    """Tactilus insole inside the prosthesis shoe (§II, §V): each scan is the truth plus noise;
    the reading is the mean of the last ``average_scans`` scans (a delay of (N−1)/2 scans).
    State: a ring of N scans [F_gz, M_gy], oldest first."""

    def __init__(self, model: Model, config: InsoleConfig):
        self.config = config
        self.scans = int(config.average_scans)
        self._noise = np.array([config.force_noise_n, config.moment_noise_nm])
        super().__init__(model, ports.INSOLE, ports.INSOLE_SIZE, config.scan_period_s, 2 * self.scans,
                         reactions=True)

    def truth(self, context):
        return insole_truth(self.model, self._plant_context(context), self._forces(context))

    def _scan(self, context) -> np.ndarray:
        return self.truth(context) + gaussian(self.config.seed, self._sample_index(context), self._noise)

    def _sample(self, context, x):
        return np.concatenate([x[2:], self._scan(context)])

    def _first_sample(self, context):
        return np.tile(self._scan(context), self.scans)

    def _declare_reading(self, port_name, size, state):
        self.DeclareVectorOutputPort(port_name, size, self._reading, {self.xd_ticket()})

    def _reading(self, context, output):
        output.SetFromVector(context.get_discrete_state_vector().get_value().reshape(self.scans, 2).mean(axis=0))
