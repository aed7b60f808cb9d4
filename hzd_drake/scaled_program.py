"""A ``MathematicalProgram`` in scaled decision variables, x = s ⊙ x̂.

Why: IPOPT's L-BFGS Hessian starts from a multiple of the identity in the variables it is given,
so variables of very different sizes cost it iterations. The gait NLP's accelerations reach
10² rad/s² while its shoe springs move by 10⁻³ m; with q, q̇ and q̈ scaled to order one, the
8-interval stage took 145 iterations instead of 410 from the same start, to the same optimum
(docs/findings.md §3). Drake 1.51's ``IpoptSolver`` ignores ``SetVariableScaling`` (it warns
that it does not support it), so the change of variables is made here, binding by binding, on
a copy: the original program stays as it is, and a solution maps back by x = s ⊙ x̂.

Linear constraints, bounding boxes and quadratic costs become the same kinds of binding with
scaled coefficients; every other evaluator becomes x̂ ↦ e(s ⊙ x̂), with its exact derivatives and
its declared gradient sparsity: through the evaluator's ``Differentiable`` where the caller
gives it (``callables``), else by wrapping the evaluator (the chain rule through AutoDiff).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from pydrake.solvers import MathematicalProgram


def scaled_program(prog: MathematicalProgram, scale, callables: Mapping | None = None) -> MathematicalProgram:
    """The copy of ``prog`` in x̂ = x / ``scale`` (one positive, finite factor per decision
    variable, in ``prog.decision_variables()`` order); its variables come in the same order.
    ``callables`` maps evaluators of ``prog`` to the ``node_dynamics.Differentiable`` they were
    made from (``GaitProgram.differentiable``)."""
    scale = np.asarray(scale, float)
    if scale.shape != (prog.num_vars(),) or not np.all(np.isfinite(scale) & (scale > 0)):
        raise ValueError(f"need {prog.num_vars()} finite scale factors > 0, got shape {scale.shape}")
    callables = callables or {}
    new = MathematicalProgram()
    x_hat = new.NewContinuousVariables(prog.num_vars(), "x_hat")

    def rebound(binding):
        index = prog.FindDecisionVariableIndices(binding.variables())
        return binding.evaluator(), scale[index], x_hat[index]

    for binding in prog.GetAllConstraints():
        e, s, z = rebound(binding)
        kind = type(e).__name__
        if kind == "BoundingBoxConstraint":
            added = new.AddBoundingBoxConstraint(e.lower_bound() / s, e.upper_bound() / s, z)
        elif kind == "LinearEqualityConstraint":
            added = new.AddLinearEqualityConstraint(e.GetDenseA() * s, e.lower_bound(), z)
        elif kind == "LinearConstraint":
            added = new.AddLinearConstraint(e.GetDenseA() * s, e.lower_bound(), e.upper_bound(), z)
        else:
            f = callables[e].scaled(s) if e in callables else (lambda x, e=e, s=s: e.Eval(s * x))
            added = new.AddConstraint(f, e.lower_bound(), e.upper_bound(), z)
            pattern = e.gradient_sparsity_pattern()
            if pattern is not None:
                added.evaluator().SetGradientSparsityPattern(pattern)
        added.evaluator().set_description(e.get_description())
    for binding in prog.GetAllCosts():
        e, s, z = rebound(binding)
        if type(e).__name__ == "QuadraticCost":
            new.AddQuadraticCost(e.Q() * np.outer(s, s), e.b() * s, e.c(), z)
        else:
            new.AddCost(callables[e].scaled(s) if e in callables else (lambda x, e=e, s=s: e.Eval(s * x)[0]), z)
    return new
