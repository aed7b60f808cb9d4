"""``tick_benchmark``: controller tick times per domain, persistent program vs one rebuilt every
tick (DESIGN §7: performance figures come from ``hzd-drake bench``, not from timed tests)."""

from __future__ import annotations

import time

import numpy as np

from hzd_drake import ports
from hzd_drake.controllers.prosthesis_controller import Memory, ProsthesisControl


def tick_benchmark(subject_number: int = 1, mode: str = "sensor", ticks: int = 300, solver: str | None = None) -> dict:
    """Median and p99 tick time (ms) per domain on the shipped optimized gait's node states
    (perturbed) with the forces the prosthesis would sense there (``gait_signals``), for the
    persistent program and for one rebuilt every tick: {domain: {median, p99, rebuilt_median,
    rebuilt_p99}}."""
    from hzd_drake.controllers.gait_signals import node_signals
    from hzd_drake.gait import load_shipped_gait
    from hzd_drake.model import Model
    from hzd_drake.subject import reference_subject

    subject = reference_subject(subject_number)
    model, full, gait = Model(subject, subsystem=True), Model(subject), load_shipped_gait(subject_number)
    rng = np.random.default_rng(0)
    controls = {persistent: ProsthesisControl(model, gait, mode, persistent=persistent, solver=solver)
                for persistent in (True, False)}
    report = {}
    for index, domain in enumerate(ports.DOMAIN_NAMES):
        nodes = node_signals(full, model, gait, domain)
        times = {True: [], False: []}
        for k in range(ticks):
            node = k % len(nodes.t)
            encoders, imu, load_cell, insole = nodes.sensors(node, model)
            encoders = encoders + rng.normal(scale=[0.02, 0.02, 0.2, 0.2])
            memory = Memory(index, -float(nodes.t[node]), 0)
            for persistent, control in controls.items():
                start = time.perf_counter()
                control.tick(0.0, encoders, imu, load_cell, insole, index, memory)
                times[persistent].append(time.perf_counter() - start)
        ms = {p: 1e3 * np.array(x[10:]) for p, x in times.items()}  # skip the first (warm-up) ticks
        report[domain] = {"median": float(np.median(ms[True])), "p99": float(np.percentile(ms[True], 99)),
                          "rebuilt_median": float(np.median(ms[False])),
                          "rebuilt_p99": float(np.percentile(ms[False], 99))}
    return report
