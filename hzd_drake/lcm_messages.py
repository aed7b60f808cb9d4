"""LCM messages of the AMPRO3 link (paper §V): what the BeagleBone exchanges with its devices —
the ELMO drives (encoders in, torque command out), the Yost IMU, the M3564F load cell through
its M8131 conditioner, and the UP Board that scans the Tactilus insole.

The load cell uses Drake's own ``drake.lcmt_force_torque`` (a 6-axis sensor, timestamp in ms).
The other streams are small fixed-size messages written without lcm-gen: Drake's Python LCM
systems only call ``lcm_type()``, ``msg.encode()`` and ``lcm_type.decode(data)`` (notes §7).
Their wire format follows lcm-gen's: an 8-byte type fingerprint, then big-endian fields.
"""

from __future__ import annotations

import hashlib
import struct

from drake import lcmt_force_torque

__all__ = ["lcmt_force_torque", "prosthesis_encoders_t", "thigh_imu_t", "insole_t", "prosthesis_command_t"]


class _FixedMessage:
    """A message of ``utime`` (int64, µs) and named doubles; subclasses list ``FIELDS``."""

    FIELDS: tuple[str, ...] = ()
    __slots__ = ("utime", "values")

    def __init__(self, utime: int = 0, values=None):
        self.utime = int(utime)
        self.values = [0.0] * len(self.FIELDS) if values is None else [float(x) for x in values]
        if len(self.values) != len(self.FIELDS):
            raise ValueError(f"{type(self).__name__} takes {len(self.FIELDS)} values, got {len(self.values)}")

    @classmethod
    def _fingerprint(cls) -> bytes:
        # Changes whenever the name or the field list changes, like lcm-gen's type hash.
        return hashlib.sha256(f"{cls.__name__}:{','.join(cls.FIELDS)}".encode()).digest()[:8]

    @classmethod
    def _format(cls) -> str:
        return f">q{len(cls.FIELDS)}d"

    def encode(self) -> bytes:
        return self._fingerprint() + struct.pack(self._format(), self.utime, *self.values)

    @classmethod
    def decode(cls, data: bytes):
        if data[:8] != cls._fingerprint():
            raise ValueError(f"not a {cls.__name__} message (fingerprint mismatch)")
        utime, *values = struct.unpack(cls._format(), data[8:])
        return cls(utime, values)

    def __eq__(self, other) -> bool:
        return type(other) is type(self) and (self.utime, self.values) == (other.utime, other.values)

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={v:.6g}" for k, v in zip(self.FIELDS, self.values))
        return f"{type(self).__name__}(utime={self.utime}, {fields})"


class prosthesis_encoders_t(_FixedMessage):
    """ELMO drive feedback: joint angles (rad) and drive-reported rates (rad/s)."""

    FIELDS = ("theta_pk", "theta_pa", "dtheta_pk", "dtheta_pa")


class thigh_imu_t(_FixedMessage):
    """Yost IMU on the iWalk: socket-frame pitch (rad), pitch rate (rad/s), velocity (m/s)."""

    FIELDS = ("pitch", "pitch_rate", "v_x", "v_z")


class insole_t(_FixedMessage):
    """UP Board insole summary: vertical force (N) and pitch moment (N·m) about the insole point."""

    FIELDS = ("f_z", "m_y")


class prosthesis_command_t(_FixedMessage):
    """BeagleBone → ELMO drives: joint torques (N·m)."""

    FIELDS = ("tau_pk", "tau_pa")
