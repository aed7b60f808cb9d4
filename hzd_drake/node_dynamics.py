"""Values and exact Jacobians of the model functions a collocation node needs, for
``MathematicalProgram`` constraints (paper §II eq. (1), §III).

Drake hands a Python constraint either floats or AutoDiffXd arrays holding the derivatives of
its arguments with respect to all bound variables. Each function here computes its value and its
Jacobian with respect to its own arguments — the expensive q, q̇ part with Drake's AutoDiff
plant, the rest in closed form — and chains them onto the incoming derivatives (a pattern
measured faster than AutoDiff through every argument, notes/drake-1.51.md §5).

Cost model (measured, Drake 1.51): a double plant call takes a few µs, an AutoDiff one
100–300 µs whatever the number of partials (it is allocation-bound). IPOPT asks for constraint
values (floats) and Jacobians (AutoDiff) in separate passes, so the value path stays in double,
and each node makes one AutoDiff pass over (q, q̇) that its dynamics and holonomic constraints
share (``_node``).
"""

from __future__ import annotations

from collections import OrderedDict
from typing import NamedTuple

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces_

from hzd_drake.domain_dynamics import constraint_rows
from hzd_drake.model import Model

NODE_CACHE_SIZE = 256  # node passes kept: a domain's dynamics bindings all run before its holonomic ones


class Differentiable:
    """A Drake constraint or cost callable from ``evaluate(x, jacobian: bool) -> (value,
    Jacobian or None)`` on floats: Drake hands it floats, or AutoDiffXd arrays holding the
    derivatives of its arguments, and gets the same kind back, the Jacobian chained onto the
    incoming derivatives. ``scaled(s)`` is the same function of x̂ with x = s ⊙ x̂, for a program
    in scaled variables (``scaled_program``): evaluated here in floats, with the chain rule on the
    Jacobian's columns, instead of through a second Drake evaluator on AutoDiff objects, which
    took a quarter of the gait NLP's function time. ``scalar``: a cost (the one value, not an
    array)."""

    def __init__(self, evaluate, *, scalar: bool = False, scale=None):
        self._evaluate, self.scalar, self._scale = evaluate, scalar, scale

    def scaled(self, scale) -> Differentiable:
        scale = np.asarray(scale, float)
        return Differentiable(self._evaluate, scalar=self.scalar,
                              scale=scale if self._scale is None else self._scale * scale)

    def __call__(self, z):
        autodiff = z.dtype == object
        x = ExtractValue(z).ravel() if autodiff else np.asarray(z, float)
        if self._scale is not None:
            x = self._scale * x
        if autodiff:
            value, jacobian = self._evaluate(x, True)
            if self._scale is not None:
                jacobian = jacobian * self._scale
            result = InitializeAutoDiff(value, jacobian @ ExtractGradient(z)).ravel()
        else:
            result = self._evaluate(x, False)[0]
        return result[0] if self.scalar else result


def autodiff_wrap(function) -> Differentiable:
    """``function(z, jacobian: bool) -> (value, jacobian or None)`` on floats as a Drake
    callable. A non-finite z gives NaN (value and derivatives) instead of reaching the plant,
    which refuses it with an exception that would end the solve: IPOPT treats a NaN at a trial
    point as an evaluation error and shortens the step."""
    sizes = {}

    def evaluate(x, jacobian):
        if np.all(np.isfinite(x)):
            return function(x, jacobian)
        if x.size not in sizes:  # the value's length, learned once at z = 0
            sizes[x.size] = len(function(np.zeros(x.size), False)[0])
        nan = np.full(sizes[x.size], np.nan)
        return nan, np.full((nan.size, x.size), np.nan) if jacobian else None

    return Differentiable(evaluate)


def complex_step(function, step: float = 1e-30, *, scalar: bool = False) -> Differentiable:
    """``function(Z)``, numpy code on a (n, batch) array that also works for complex numbers, as
    a Drake callable with exact derivatives by the complex step: all n directions are evaluated
    in one batched call (cheap for small algebraic functions — the outputs, defects and costs of
    the collocation)."""
    directions = {}

    def evaluate(x, jacobian):
        if not jacobian:
            return np.real(function(x[:, None])[:, 0]), None
        if x.size not in directions:
            directions[x.size] = 1j * step * np.eye(x.size)
        values = function(x[:, None] + directions[x.size])
        return values.real[:, 0], values.imag / step

    return Differentiable(evaluate, scalar=scalar)


class Node(NamedTuple):
    """One node's AutoDiff pass, as values and Jacobians with respect to (q, q̇)."""

    tau: np.ndarray  # D a + H (force elements applied, no inputs or contact forces)
    dtau: np.ndarray  # (n, 2n)
    J: np.ndarray  # J_h (m, n)
    dJ: np.ndarray  # ∂J_h/∂(q, q̇) (m, n, 2n)
    acc: np.ndarray  # J_h a + J̇_h q̇ (m,)
    dacc: np.ndarray  # its derivative at fixed a (m, 2n)


class NodeFunctions:
    """Dynamics, impact and contact kinematics of one model, with Jacobians."""

    def __init__(self, model: Model):
        self.model = model
        self.plant = model.plant
        self.context = self.plant.CreateDefaultContext()
        self.plant_ad = model.plant.ToAutoDiffXd()
        self.context_ad = self.plant_ad.CreateDefaultContext()
        self.forces = MultibodyForces_[float](self.plant)
        self.forces_ad = MultibodyForces_[AutoDiffXd](self.plant_ad)
        self.no_forces_ad = MultibodyForces_[AutoDiffXd](self.plant_ad)  # stays zero
        self.n = self.plant.num_velocities()
        self.B = model.actuation_matrix()
        self.world = self.plant.world_frame()
        self.world_ad = self.plant_ad.world_frame()
        self._layouts = {}
        self._nodes = OrderedDict()

    def rows(self, contacts) -> list[tuple[str, str]]:
        return constraint_rows(self.model, contacts)

    # -- state and point kinematics ----------------------------------------------------------------
    def _set(self, q, v):
        self.plant.SetPositionsAndVelocities(self.context, np.concatenate([q, v]))
        return self.context

    def _set_ad(self, q, v):
        """The AutoDiff context at (q, v) with partials with respect to (q, v)."""
        self.plant_ad.SetPositionsAndVelocities(self.context_ad, InitializeAutoDiff(np.concatenate([q, v])).ravel())
        return self.context_ad

    def _layout(self, rows, ad: bool):
        """The rows' points grouped by body, [(body frame, p_BQ (3×k))], and the index of each
        (point, axis) row in the per-point (x, y, z) stack of those groups."""
        key = (tuple(rows), ad)
        if key not in self._layouts:
            plant = self.plant_ad if ad else self.plant
            groups: dict[str, tuple] = {}
            for point in dict.fromkeys(p for p, _ in rows):
                frame = plant.GetFrameByName(point)
                body = frame.body().body_frame()
                entry = groups.setdefault(body.name(), (body, [], []))
                entry[1].append(frame.GetFixedPoseInBodyFrame().translation())
                entry[2].append(point)
            order = [p for _, _, points in groups.values() for p in points]
            index = np.array([3 * order.index(p) + "xyz".index(axis) for p, axis in rows], int)
            self._layouts[key] = ([(body, np.array(p).T) for body, p, _ in groups.values()], index)
        return self._layouts[key]

    def _rows_jacobian(self, rows, context, ad: bool = False) -> np.ndarray:
        """Translational-velocity Jacobian rows (point, axis), any scalar: one Drake call per body."""
        plant, world = (self.plant_ad, self.world_ad) if ad else (self.plant, self.world)
        groups, index = self._layout(rows, ad)
        blocks = [plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, body, p, world, world)
                  for body, p in groups]
        return np.vstack(blocks)[index]

    def _rows_bias(self, rows, context, ad: bool = False) -> np.ndarray:
        """J̇ q̇ of the rows (point, axis), any scalar."""
        plant, world = (self.plant_ad, self.world_ad) if ad else (self.plant, self.world)
        groups, index = self._layout(rows, ad)
        blocks = [plant.CalcBiasTranslationalAcceleration(context, JacobianWrtVariable.kV, body, p, world, world)
                  for body, p in groups]
        return np.concatenate([b.ravel(order="F") for b in blocks])[index]

    def _jacobian_ad(self, rows, context):
        """(J, ∂J/∂(q, q̇)) of the rows at the AutoDiff context."""
        J = self._rows_jacobian(rows, context, ad=True)
        return ExtractValue(J), ExtractGradient(J.ravel()).reshape(*J.shape, -1)

    def _inverse_dynamics(self, context, a, ad: bool = False):
        """D a + H with the force elements (gravity, ground springs, joint damping) applied."""
        plant, forces = (self.plant_ad, self.forces_ad) if ad else (self.plant, self.forces)
        plant.CalcForceElementsContribution(context, forces)
        return plant.CalcInverseDynamics(context, a, forces)

    # -- one AutoDiff pass per node --------------------------------------------------------------
    def _node(self, rows, q, v, a) -> Node:
        """The node's inverse dynamics and contact kinematics with their (q, q̇) derivatives, kept
        for the node's other constraint: the solver evaluates the dynamics and holonomic
        constraints of a node at the same (q, q̇, a), and the AutoDiff pass dominates both."""
        key = (tuple(rows), np.concatenate([q, v, a]).tobytes())
        if key in self._nodes:
            self._nodes.move_to_end(key)
            return self._nodes[key]
        context = self._set_ad(q, v)
        tau = self._inverse_dynamics(context, a, ad=True)
        J, dJ = self._jacobian_ad(rows, context)
        bias = self._rows_bias(rows, context, ad=True)
        node = Node(ExtractValue(tau).ravel(), ExtractGradient(tau), J, dJ,
                    J @ a + ExtractValue(bias).ravel(), np.einsum("ijk,j->ik", dJ, a) + ExtractGradient(bias))
        self._nodes[key] = node
        if len(self._nodes) > NODE_CACHE_SIZE:
            self._nodes.popitem(last=False)
        return node

    # -- eq. (1): D(q) a + H(q, v) − B u − J_hᵀ λ = 0 -----------------------------------------
    def dynamics(self, contacts, u_scale: float, force_scale: float, locks=()):
        """Residual over z = (q, v, a, û, λ̂) with u = u_scale·û, λ = force_scale·λ̂; λ holds the
        contact rows, then one generalized force per locked coordinate index in ``locks``."""
        n, rows = self.n, self.rows(contacts)
        m = len(rows)
        B = self.B
        E = np.eye(n)[list(locks)]

        def function(z, jacobian):
            q, v, a = z[:n], z[n : 2 * n], z[2 * n : 3 * n]
            u = u_scale * z[3 * n : 3 * n + B.shape[1]]
            lam = force_scale * z[3 * n + B.shape[1] :]
            applied = B @ u + E.T @ lam[m:]
            if not jacobian:
                context = self._set(q, v)
                J = self._rows_jacobian(rows, context)
                return self._inverse_dynamics(context, a) - J.T @ lam[:m] - applied, None
            node = self._node(rows, q, v, a)
            dqv = node.dtau - np.einsum("i,ijk->jk", lam[:m], node.dJ)
            M = self.plant.CalcMassMatrix(self._set(q, v))
            jac = np.hstack([dqv, M, -u_scale * B, -force_scale * np.vstack([node.J, E]).T])
            return node.tau - node.J.T @ lam[:m] - applied, jac

        return autodiff_wrap(function)

    def contact_acceleration(self, contacts):
        """J_h a + J̇_h v over z = (q, v, a): the acceleration-level holonomic constraint of eq. (1)."""
        n, rows = self.n, self.rows(contacts)

        def function(z, jacobian):
            q, v, a = z[:n], z[n : 2 * n], z[2 * n :]
            if not jacobian:
                context = self._set(q, v)
                return self._rows_jacobian(rows, context) @ a + self._rows_bias(rows, context), None
            node = self._node(rows, q, v, a)
            return node.acc, np.hstack([node.dacc, node.J])

        return autodiff_wrap(function)

    # -- Δ of a strike: D(q)(v⁺ − v⁻) − J_hᵀ Λ = 0 and J_h v⁺ = 0 -------------------------------
    def impact(self, contacts, impulse_scale: float, locks=()):
        """Residual over z = (q, v⁻, v⁺, Λ̂), Λ = impulse_scale·Λ̂: momentum balance and J_h v⁺,
        J_h holding the contact rows and then the locked coordinates' unit rows."""
        n, rows = self.n, self.rows(contacts)
        m = len(rows) + len(locks)
        E = np.eye(n)[list(locks)]

        def function(z, jacobian):
            q, vm, vp = z[:n], z[n : 2 * n], z[2 * n : 3 * n]
            Lam = impulse_scale * z[3 * n :]
            context = self._set(q, np.zeros(n))
            M = self.plant.CalcMassMatrix(context)
            J = np.vstack([self._rows_jacobian(rows, context), E])
            value = np.concatenate([M @ (vp - vm) - J.T @ Lam, J @ vp])
            if not jacobian:
                return value, None
            # D(q) w = inverse dynamics at q̇ = 0 with no forces: its AutoDiff gives ∂(D w)/∂q.
            context = self._set_ad(q, np.zeros(n))
            dMw = ExtractGradient(self.plant_ad.CalcInverseDynamics(context, vp - vm, self.no_forces_ad))[:, :n]
            dJ = self._jacobian_ad(rows, context)[1][:, :, :n]
            top = np.hstack([dMw - np.einsum("i,ijk->jk", Lam[: len(rows)], dJ), -M, M, -impulse_scale * J.T])
            dJvp = np.vstack([np.einsum("ijk,j->ik", dJ, vp), np.zeros((len(locks), n))])
            bottom = np.hstack([dJvp, np.zeros((m, n)), J, np.zeros((m, m))])
            return value, np.vstack([top, bottom])

        return autodiff_wrap(function)

    # -- contact kinematics ----------------------------------------------------------------------
    def heights(self, points):
        """z of the named points over z = q (q̇ = v here, so ∂z/∂q is the velocity Jacobian row)."""
        rows = [(p, "z") for p in points]

        def function(q, jacobian):
            context = self._set(q, np.zeros(self.n))
            groups, index = self._layout(rows, False)
            p = np.concatenate([self.plant.CalcPointsPositions(context, body, p_BQ, self.world).ravel(order="F")
                                for body, p_BQ in groups])[index]
            return p, self._rows_jacobian(rows, context) if jacobian else None

        return autodiff_wrap(function)

    def vertical_velocity(self, point):
        """ż of a point over z = (q, v): J_z(q) v."""
        n, rows = self.n, [(point, "z")]

        def function(z, jacobian):
            q, v = z[:n], z[n:]
            if not jacobian:
                return self._rows_jacobian(rows, self._set(q, v)) @ v, None
            J, dJ = self._jacobian_ad(rows, self._set_ad(q, v))
            return J @ v, np.hstack([np.einsum("ijk,j->ik", dJ[:, :, :n], v), J])

        return autodiff_wrap(function)
