"""Values and exact Jacobians of the model functions a collocation node needs, for
``MathematicalProgram`` constraints (paper §II eq. (1), §III).

Drake hands a Python constraint either floats or AutoDiffXd arrays holding the derivatives of
its arguments with respect to all bound variables. Each function here computes its value and its
Jacobian with respect to its own arguments — the expensive q, q̇ part with Drake's AutoDiff
plant, the rest in closed form — and chains them onto the incoming derivatives (a pattern
measured faster than AutoDiff through every argument, notes/drake-1.51.md §5).
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.multibody.math import SpatialForce_
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces_

from hzd_drake.domain_dynamics import constraint_rows
from hzd_drake.model import Model


def autodiff_wrap(function):
    """Turn ``function(z, jacobian: bool) -> (value, jacobian or None)`` on floats into a Drake
    constraint callable."""

    def evaluate(z):
        if z.dtype == object:
            value, jacobian = function(ExtractValue(z).ravel(), True)
            return InitializeAutoDiff(value, jacobian @ ExtractGradient(z)).ravel()
        return function(z, False)[0]

    return evaluate


def complex_step(function, step: float = 1e-30):
    """Turn ``function(Z)``, numpy code on a (n, batch) array that also works for complex
    numbers, into a Drake constraint callable with exact derivatives by the complex step:
    all n directions are evaluated in one batched call (cheap for small algebraic functions —
    the outputs, defects and costs of the collocation)."""

    def evaluate(z):
        if z.dtype == object:
            x = ExtractValue(z).ravel()
            values = function(x[:, None] + 1j * step * np.eye(x.size))
            return InitializeAutoDiff(values.real[:, 0], (values.imag / step) @ ExtractGradient(z)).ravel()
        return np.real(function(np.asarray(z, float)[:, None])[:, 0])

    return evaluate


class NodeFunctions:
    """Dynamics, impact and contact kinematics of one model, with Jacobians."""

    def __init__(self, model: Model):
        self.model = model
        self.plant = model.plant
        self.plant_ad = model.plant.ToAutoDiffXd()
        self.context_ad = self.plant_ad.CreateDefaultContext()
        self.n = self.plant.num_velocities()
        self.B = model.actuation_matrix()
        self._frames = {}

    def rows(self, contacts) -> list[tuple[str, str]]:
        return constraint_rows(self.model, contacts)

    def _frame(self, name, ad: bool):
        key = (name, ad)
        if key not in self._frames:
            self._frames[key] = (self.plant_ad if ad else self.plant).GetFrameByName(name)
        return self._frames[key]

    def _set_ad(self, q, v, nq_partials: int):
        """Set the AutoDiff context with partials with respect to (q) or (q, v)."""
        x = InitializeAutoDiff(np.concatenate([q, v]) if nq_partials > self.n else q).ravel()
        if nq_partials > self.n:
            self.plant_ad.SetPositionsAndVelocities(self.context_ad, x)
        else:
            self.plant_ad.SetPositions(self.context_ad, x)
            self.plant_ad.SetVelocities(self.context_ad, np.array([AutoDiffXd(vi) for vi in v]))
        return self.context_ad

    def _points_by_body(self, contacts, plant):
        """[(body frame, p_BQ (3×N), names)] grouping the contact points body by body."""
        key = (tuple(contacts), plant is self.plant_ad)
        if key not in self._frames:
            groups: dict[str, tuple] = {}
            for name in contacts:
                frame = plant.GetFrameByName(name)
                body = frame.body().body_frame()
                entry = groups.setdefault(body.name(), (body, [], []))
                entry[1].append(frame.GetFixedPoseInBodyFrame().translation())
                entry[2].append(name)
            self._frames[key] = [(body, np.array(p).T, names) for body, p, names in groups.values()]
        return self._frames[key]

    def _row_index(self, contacts) -> np.ndarray:
        """Rows of the per-point (x, y, z) stack, body by body, that make up J_h."""
        order = [name for _, _, names in self._points_by_body(contacts, self.plant) for name in names]
        return np.array([3 * order.index(p) + (0 if axis == "x" else 2) for p, axis in self.rows(contacts)], int)

    def _rows_jacobian(self, contacts, context, plant) -> np.ndarray:
        """J_h rows (domain layout) with any scalar type: one Drake call per body."""
        world = plant.world_frame()
        blocks = [plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, body, p, world, world)
                  for body, p, _ in self._points_by_body(contacts, plant)]
        return np.vstack(blocks)[self._row_index(contacts)]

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
                context = self.model.set_state(q, v)
                return self._inverse_dynamics(self.plant, context, a, rows, lam[:m]) - applied, None
            context = self._set_ad(q, v, 2 * n)
            a_ad = np.array([AutoDiffXd(x) for x in a])
            r = self._inverse_dynamics(self.plant_ad, context, a_ad, rows, lam[:m])
            pc = self.model.set_state(q, v)
            J = np.vstack([self._rows_jacobian(contacts, pc, self.plant).reshape(m, n), E])
            jac = np.hstack([ExtractGradient(r), self.plant.CalcMassMatrix(pc), -u_scale * B, -force_scale * J.T])
            return ExtractValue(r).ravel() - applied, jac

        return autodiff_wrap(function)

    def _inverse_dynamics(self, plant, context, a, rows, lam):
        """D a + H − J_hᵀ λ: inverse dynamics with the force elements (gravity, ground springs,
        joint damping) and the contact forces applied."""
        ad = plant is self.plant_ad
        forces = (MultibodyForces_[AutoDiffXd] if ad else MultibodyForces_[float])(plant)
        plant.CalcForceElementsContribution(context, forces)
        scalar = AutoDiffXd if ad else float
        world = plant.world_frame()
        for (point, axis), f in zip(rows, lam):
            frame = self._frame(point, ad)
            force = np.array([scalar(0.0)] * 3, dtype=object if ad else float)
            force[0 if axis == "x" else 2] = scalar(f)
            R_WB = frame.body().EvalPoseInWorld(context).rotation().matrix()
            p_BQ_W = R_WB @ frame.GetFixedPoseInBodyFrame().translation()
            zero = np.array([scalar(0.0)] * 3, dtype=force.dtype)
            frame.body().AddInForce(context, p_BQ_W, (SpatialForce_[AutoDiffXd] if ad else SpatialForce_[float])(zero, force), world, forces)
        return plant.CalcInverseDynamics(context, a, forces)

    def contact_acceleration(self, contacts):
        """J_h a + J̇_h v over z = (q, v, a): the acceleration-level holonomic constraint of eq. (1)."""
        n, rows = self.n, self.rows(contacts)

        def function(z, jacobian):
            q, v, a = z[:n], z[n : 2 * n], z[2 * n :]
            if not jacobian:
                context = self.model.set_state(q, v)
                J = self._rows_jacobian(contacts, context, self.plant)
                return J @ a + self._rows_bias(contacts, context, self.plant), None
            context = self._set_ad(q, v, 2 * n)
            J = self._rows_jacobian(contacts, context, self.plant_ad)
            r = J @ a + self._rows_bias(contacts, context, self.plant_ad)
            return ExtractValue(r).ravel(), np.hstack([ExtractGradient(r), ExtractValue(J).reshape(len(rows), n)])

        return autodiff_wrap(function)

    def _rows_bias(self, contacts, context, plant) -> np.ndarray:
        """J̇_h v rows (domain layout) with any scalar type."""
        world = plant.world_frame()
        blocks = [plant.CalcBiasTranslationalAcceleration(context, JacobianWrtVariable.kV, body, p, world, world)
                  for body, p, _ in self._points_by_body(contacts, plant)]
        return np.vstack([block.reshape(-1, 1, order="F") for block in blocks]).ravel()[self._row_index(contacts)]

    # -- Δ of a strike: D(q)(v⁺ − v⁻) − J_hᵀ Λ = 0 and J_h v⁺ = 0 -------------------------------
    def impact(self, contacts, impulse_scale: float, locks=()):
        """Residual over z = (q, v⁻, v⁺, Λ̂), Λ = impulse_scale·Λ̂: momentum balance and J_h v⁺,
        J_h holding the contact rows and then the locked coordinates' unit rows."""
        n = self.n
        m = len(self.rows(contacts)) + len(locks)
        E = np.eye(n)[list(locks)]

        def function(z, _):
            q, vm, vp = z[:n], z[n : 2 * n], z[2 * n : 3 * n]
            Lam = impulse_scale * z[3 * n :]
            context = self._set_ad(q, np.zeros(n), n)
            M = self.plant_ad.CalcMassMatrix(context)
            J = np.vstack([self._rows_jacobian(contacts, context, self.plant_ad).reshape(-1, n),
                           E.astype(object) * AutoDiffXd(1.0)])
            r = np.concatenate([M @ (vp - vm) - J.T @ Lam, J @ vp])
            dq = ExtractGradient(r)
            Mv, Jv = ExtractValue(M), ExtractValue(J)
            top = np.hstack([dq[:n], -Mv, Mv, -impulse_scale * Jv.T])
            bottom = np.hstack([dq[n:], np.zeros((m, n)), Jv, np.zeros((m, m))])
            return ExtractValue(r).ravel(), np.vstack([top, bottom])

        return autodiff_wrap(function)

    # -- contact kinematics ----------------------------------------------------------------------
    def heights(self, points):
        """z of the named points over z = q."""

        def function(q, jacobian):
            value = self.model.contact_positions(q, points)[:, 1]
            return value, self.model.contact_jacobian(q, points)[1::2] if jacobian else None

        return autodiff_wrap(function)

    def vertical_velocity(self, point):
        """ż of a point over z = (q, v): J_z(q) v."""
        n = self.n

        def function(z, _):
            q, v = z[:n], z[n:]
            context = self._set_ad(q, np.zeros(n), n)
            J = self.plant_ad.CalcJacobianTranslationalVelocity(
                context, JacobianWrtVariable.kV, self._frame(point, True), np.zeros(3),
                self.plant_ad.world_frame(), self.plant_ad.world_frame(),
            )[2]
            r = np.array([J @ v])
            return ExtractValue(r).ravel(), np.hstack([ExtractGradient(r), ExtractValue(J).reshape(1, n)])

        return autodiff_wrap(function)
