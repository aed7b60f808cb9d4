"""Largest eigenvalues (by real part) of the closed-loop vector field ẋ = f(x, u(x)) of the
exact model under the output-zeroing controller, by central differences, at three nodes of
each domain of a shipped gait: where the zero dynamics amplify errors (docs/findings.md §3).

    python trajopt/closed_loop_eigenvalues.py [SUBJECT] [--gait FILE] [--count 3]
"""

import argparse
import sys

import numpy as np

from hzd_drake.controllers.human import affine_dynamics
from hzd_drake.controllers.output_zeroing import OutputZeroingControl
from hzd_drake.gait import Gait, load_shipped_gait
from hzd_drake.model import Model
from hzd_drake.phase import DOMAINS
from hzd_drake.subject import REFERENCE_SUBJECTS


def vector_field(model: Model, control: OutputZeroingControl):
    """(x, domain, t) ↦ ẋ of the exact model in the domain under the controller's torque."""
    n = model.num_positions

    def f(x, domain, t):
        q, v = x[:n], x[n:]
        u = control.command(domain, q, v, t).u
        X, x0, _, _ = affine_dynamics(model, control.system.domain(domain).contacts, q, v, control.inputs[domain],
                                      np.zeros(n))
        return np.concatenate([v, X @ u + x0])

    return f


def largest_eigenvalues(f, x, domain: str, t: float, count: int, h: float = 1e-6) -> list[complex]:
    """The ``count`` eigenvalues of ∂f/∂x (central differences) with the largest real parts; the
    output modes, at ≈ −1/ε, are far below them."""
    J = np.column_stack([(f(x + h * e, domain, t) - f(x - h * e, domain, t)) / (2 * h) for e in np.eye(x.size)])
    return sorted(np.linalg.eigvals(J), key=lambda z: -z.real)[:count]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("subject", nargs="?", type=int, default=1, choices=sorted(REFERENCE_SUBJECTS),
                        help="reference subject (default 1)")
    parser.add_argument("--gait", help="a gait file of that subject instead of its shipped gait")
    parser.add_argument("--count", type=int, default=3, help="eigenvalues per node (default 3)")
    args = parser.parse_args(argv)
    subject = REFERENCE_SUBJECTS[args.subject]
    gait = Gait.load(args.gait, subject) if args.gait else load_shipped_gait(args.subject)
    model = Model(subject)
    f = vector_field(model, OutputZeroingControl(model, gait))
    for domain in DOMAINS:
        nodes = gait.domains[domain]
        columns = []
        for k in (2, len(nodes.t) // 2, len(nodes.t) - 3):
            x = np.concatenate([nodes.q[k], nodes.v[k]])
            columns.append(", ".join(f"{z.real:+.1f}{z.imag:+.1f}i"
                                     for z in largest_eigenvalues(f, x, domain, nodes.t[k], args.count)))
        print(domain, " | ".join(columns))
    return 0


if __name__ == "__main__":
    sys.exit(main())
