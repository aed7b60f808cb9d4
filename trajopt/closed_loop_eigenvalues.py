"""Largest eigenvalues (by real part) of the closed-loop vector field ẋ = f(x, u(x)) of the
exact model under the output-zeroing controller, by central differences, at three nodes of
each domain of a shipped gait: where the zero dynamics amplify errors (docs/findings.md §3).

    python trajopt/closed_loop_eigenvalues.py 1
"""
import sys

import numpy as np
from hzd_drake.gait import load_shipped_gait
from hzd_drake.model import Model
from hzd_drake.subject import REFERENCE_SUBJECTS
from hzd_drake.controllers.output_zeroing import OutputZeroingControl
from hzd_drake.controllers.human import affine_dynamics
n = int(sys.argv[1]) if len(sys.argv) > 1 else 1
g, m = load_shipped_gait(n), Model(REFERENCE_SUBJECTS[n])
c = OutputZeroingControl(m, g)
nq = m.num_positions


def f(x, d, t):
    q, v = x[:nq], x[nq:]
    u = c.command(d, q, v, t).u
    X, xx, _, _ = affine_dynamics(m, c.system.domain(d).contacts, q, v, c.inputs[d], np.zeros(nq))
    return np.concatenate([v, X @ u + xx])


for d in ("rhs", "rts", "rhl", "lhs", "lts", "lhl"):
    tr = g.domains[d]
    out = []
    for k in (2, len(tr.t) // 2, len(tr.t) - 3):
        x, h = np.concatenate([tr.q[k], tr.v[k]]), 1e-6
        J = np.column_stack([(f(x + h * e, d, tr.t[k]) - f(x - h * e, d, tr.t[k])) / (2 * h) for e in np.eye(2 * nq)])
        big = sorted(np.linalg.eigvals(J), key=lambda z: -z.real)[:3]  # the output modes are at ≈ −1/ε
        out.append(", ".join(f"{z.real:+.1f}{z.imag:+.1f}i" for z in big))
    print(d, " | ".join(out))
