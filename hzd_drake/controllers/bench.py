"""``tick_benchmark``: controller tick times per domain, persistent program vs one rebuilt every
tick (DESIGN §7: performance figures come from ``hzd-drake bench``, not from timed tests)."""

from __future__ import annotations

import time

import numpy as np

from hzd_drake import human_data as hd
from hzd_drake import ports
from hzd_drake.controllers.gait import human_data_gait, surface_state
from hzd_drake.controllers.prosthesis_controller import Memory, ProsthesisControl


def sensor_vectors(model, q, v):
    """(encoders, IMU) of ``ports`` for a subsystem state."""
    i = {n: model.index(n) for n in ("qbar_x", "qbar_z", "qbar_pitch", "theta_pk", "theta_pa")}
    encoders = np.array([q[i["theta_pk"]], q[i["theta_pa"]], v[i["theta_pk"]], v[i["theta_pa"]]])
    imu = np.array([q[i["qbar_pitch"]], v[i["qbar_pitch"]], v[i["qbar_x"]], v[i["qbar_z"]]])
    return encoders, imu


def tick_benchmark(subject=None, mode: str = "sensor", ticks: int = 300, solver: str | None = None) -> dict:
    """Median and p99 tick time (ms) per domain on perturbed gait states, for the persistent
    program and for one rebuilt every tick: {domain: {median, p99, rebuilt_median, rebuilt_p99}}."""
    from hzd_drake.model import Model
    from hzd_drake.subject import reference_subject

    model = Model(subject or reference_subject(1), subsystem=True)
    gait = human_data_gait(model.subject, hd.subject_data(1))
    rng = np.random.default_rng(0)
    controls = {persistent: ProsthesisControl(model, gait, mode, persistent=persistent, solver=solver)
                for persistent in (True, False)}
    report = {}
    for index, domain in enumerate(ports.DOMAIN_NAMES):
        times = {True: [], False: []}
        for k in range(ticks):
            q, v, t = surface_state(model, gait, domain, tau=(k % 50) / 50.0)
            encoders, imu = sensor_vectors(model, q, v)
            encoders = encoders + rng.normal(scale=[0.02, 0.02, 0.2, 0.2])
            for persistent, control in controls.items():
                start = time.perf_counter()
                control.tick(t, encoders, imu, [0.0, -400.0, 0.0], [400.0, 5.0], index, Memory(index, 0.0, 0))
                times[persistent].append(time.perf_counter() - start)
        ms = {p: 1e3 * np.array(x[10:]) for p, x in times.items()}  # skip the first (warm-up) ticks
        report[domain] = {"median": float(np.median(ms[True])), "p99": float(np.percentile(ms[True], 99)),
                          "rebuilt_median": float(np.median(ms[False])),
                          "rebuilt_p99": float(np.percentile(ms[False], 99))}
    return report
