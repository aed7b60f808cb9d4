"""Numbers of the hybrid model (paper §II, eq. (1)): constrained dynamics, energy, guards,
impacts and the domain sequence the unactuated physics produces. Each result is checked against
an independent computation (closed-form λ of §II, Newton's law for the whole body, a second impact
formulation, energy balance)."""

import unittest

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import DiagramBuilder

from hzd_drake import domain_dynamics as dd
from hzd_drake.body import body_plan
from hzd_drake.hybrid import ACTUATORS, Domain, six_domain_walk
from hzd_drake.hybrid_model import HybridModel, make_simulator
from hzd_drake.model import CONTACT_POINTS, Model
from hzd_drake.subject import REFERENCE_SUBJECTS

SUBJECT = REFERENCE_SUBJECTS[1]
HIP_HEIGHT = body_plan(SUBJECT).dimensions["hip_height_m"]
WALK = six_domain_walk()
MODEL = Model(SUBJECT)
RNG = np.random.default_rng(3)


def heel_strike_pose(model, split=0.3):
    """Right leg forward, left leg back by ``split`` rad, both soles touching (rhs)."""
    q = model.positions(q_z=HIP_HEIGHT * np.cos(split), theta_rh=split, theta_lh=-split)
    return dd.place_on_ground(model, ("rh", "lt"), q)


def simulator(model, domain, q, v):
    """Unactuated hybrid model of ``model`` started in ``domain`` at (q, v)."""
    builder = DiagramBuilder()
    hybrid = builder.AddSystem(HybridModel(model, WALK))
    sim = make_simulator(builder.Build(), accuracy=1e-7)
    context = hybrid.GetMyMutableContextFromRoot(sim.get_mutable_context())
    hybrid.get_input_port(0).FixValue(context, np.zeros(6))
    hybrid.set_state(context, q, v, domain)
    return sim, hybrid, context


def energy(model, x):
    q, v = x[: model.num_positions], x[model.num_positions :]
    return 0.5 * v @ model.mass_matrix(q) @ v + model.potential_energy(q)


class ConstraintTest(unittest.TestCase):
    def test_every_domain_has_full_row_rank_and_a_flat_sole_has_three_rows(self):
        q = heel_strike_pose(MODEL)
        for domain in WALK.domains:
            J = dd.constraint_jacobian(MODEL, q, domain.contacts)
            self.assertEqual(np.linalg.matrix_rank(J), J.shape[0], domain.name)
        self.assertEqual(dd.constraint_rows(MODEL, ("rh", "rt")), [("rh", "x"), ("rh", "z"), ("rt", "z")])
        self.assertEqual(np.linalg.matrix_rank(MODEL.contact_jacobian(q, ("rh", "rt"))), 3)  # 4 rows, rank 3

    def test_input_matrix_follows_actuator_order_and_domain_inputs(self):
        self.assertEqual(MODEL.actuator_names(), list(ACTUATORS))
        B = dd.input_matrix(MODEL, Domain("passive_prosthesis", ("rh",), actuated=ACTUATORS[:4]))
        np.testing.assert_array_equal(B[:, :4], MODEL.actuation_matrix()[:, :4])
        self.assertFalse(B[:, 4:].any())

    def test_place_on_ground(self):
        q = dd.place_on_ground(MODEL, ("rh", "rt"), MODEL.positions(q_z=HIP_HEIGHT + 0.01, theta_pa=0.05))
        np.testing.assert_allclose(MODEL.contact_positions(q, ("rh", "rt"))[:, 1], 0.0, atol=1e-12)


class KktTest(unittest.TestCase):
    """Eq. (1) solved as one KKT system, in every domain, at random states and inputs."""

    def setUp(self):
        self.q = heel_strike_pose(MODEL) + 0.02 * RNG.normal(size=MODEL.num_positions)
        self.v = RNG.normal(size=MODEL.num_positions)
        self.u = 20.0 * RNG.normal(size=6)

    def test_constraint_acceleration_vanishes(self):
        for domain in WALK.domains:
            dyn = dd.solve_dynamics(MODEL, domain, self.q, self.v, self.u)
            J = dd.constraint_jacobian(MODEL, self.q, domain.contacts)
            residual = J @ dyn.vdot + dd.constraint_jdot_v(MODEL, self.q, self.v, domain.contacts)
            self.assertLess(np.abs(residual).max(), 1e-9, domain.name)

    def test_forces_match_closed_form_of_section_2(self):
        """λ = (J D⁻¹ Jᵀ)⁻¹ (J D⁻¹ (H − B u) − J̇ q̇), the paper's formula (§II, for the subsystem)."""
        D, H = MODEL.mass_matrix(self.q), MODEL.bias(self.q, self.v)
        for domain in WALK.domains:
            J = dd.constraint_jacobian(MODEL, self.q, domain.contacts)
            Jdv = dd.constraint_jdot_v(MODEL, self.q, self.v, domain.contacts)
            DinvJt = np.linalg.solve(D, J.T)
            rhs = np.linalg.solve(D, H - MODEL.actuation_matrix() @ self.u) @ J.T - Jdv
            lam = np.linalg.solve(J @ DinvJt, rhs)
            dyn = dd.solve_dynamics(MODEL, domain, self.q, self.v, self.u)
            np.testing.assert_allclose(dyn.lam, lam, rtol=1e-8, atol=1e-8, err_msg=domain.name)

    def test_ground_forces_accelerate_the_centre_of_mass(self):
        """Newton for the whole body: Σλ + m g = m a_com (springs, damping, motors are internal)."""
        plant, world = MODEL.plant, MODEL.plant.world_frame()
        context = MODEL.set_state(self.q, self.v)
        Jcom = plant.CalcJacobianCenterOfMassTranslationalVelocity(context, JacobianWrtVariable.kV, world, world)
        bias = plant.CalcBiasCenterOfMassTranslationalAcceleration(context, JacobianWrtVariable.kV, world, world)
        mass = MODEL.total_mass()
        for domain in WALK.domains:
            dyn = dd.solve_dynamics(MODEL, domain, self.q, self.v, self.u)
            a_com = (Jcom @ dyn.vdot + bias)[[0, 2]]
            total = dyn.contact.forces.sum(axis=0) + mass * np.array([0.0, -9.81])
            np.testing.assert_allclose(total, mass * a_com, atol=1e-7, err_msg=domain.name)

    def test_margins_per_point_and_per_sole(self):
        dyn = dd.solve_dynamics(MODEL, WALK.domain("rts"), self.q, self.v, self.u)
        f = dyn.contact.forces
        self.assertEqual(set(dyn.contact.unilateral_margins()), {"rh", "rt"})
        self.assertEqual(dyn.contact.unilateral_margins()["rt"], f[CONTACT_POINTS.index("rt"), 1])
        rh, rt = CONTACT_POINTS.index("rh"), CONTACT_POINTS.index("rt")
        self.assertEqual(f[rt, 0], 0.0)  # the flat sole's tangential force sits on the heel row
        expected = 0.8 * (f[rh, 1] + f[rt, 1]) - abs(f[rh, 0])
        self.assertAlmostEqual(dyn.contact.friction_margins()["right_sole"], expected, places=9)


class EnergyTest(unittest.TestCase):
    def test_energy_is_conserved_in_one_domain_without_damping(self):
        """rts, unactuated, undamped: constraint forces do no work, so ½q̇ᵀDq̇ + V stays put over
        0.1 s (the heel lifts only at ~0.136 s). Damping on: energy drops far beyond the bound."""
        drifts = {}
        for damped in (False, True):
            model = Model(SUBJECT, damped=damped)
            q0 = model.positions(q_z=HIP_HEIGHT, theta_lh=0.3, theta_lk=0.6, theta_la=0.2, q_rs=0.005)
            q, v = dd.consistent_state(model, WALK.domain("rts"), q0, model.positions(q_x=0.5, theta_lh=1.0))
            sim, hybrid, context = simulator(model, "rts", q, v)
            e0, worst = energy(model, np.concatenate([q, v])), 0.0
            for t in np.linspace(0.01, 0.1, 10):
                sim.AdvanceTo(t)
                worst = max(worst, abs(energy(model, context.get_continuous_state_vector().CopyToVector()) - e0))
            self.assertEqual(hybrid.transitions(context), ())
            drifts[damped] = worst
        self.assertLess(drifts[False], 1e-5)  # J, of ~716 J; measured ~1e-7 at accuracy 1e-7
        self.assertGreater(drifts[True], 1e-2)


class ImpactTest(unittest.TestCase):
    def heel_strike(self):
        """Right heel coming down at ~0.5 m/s, slightly forward, left toe pinned (end of lhl)."""
        q = heel_strike_pose(MODEL)
        return q, dd.constrained_velocity(MODEL, ("lt",), q, MODEL.positions(q_x=0.1, q_z=-0.5))

    def test_heel_strike(self):
        q, v = self.heel_strike()
        contacts = WALK.domain("rhs").contacts
        first, second = dd.impact(MODEL, contacts, q, v), dd.impact_by_projection(MODEL, contacts, q, v)
        self.assertLess(np.abs(MODEL.contact_jacobian(q, contacts) @ first.v_plus).max(), 1e-9)
        D = MODEL.mass_matrix(q)
        self.assertLess(first.v_plus @ D @ first.v_plus, v @ D @ v)
        self.assertGreater(first.contact.normal("rh"), 0.05)
        # The pinned left toe takes no pull worth the name (the drives' reflected inertia leaves
        # it −3·10⁻⁵ N·s against the heel's 0.17 N·s).
        self.assertGreaterEqual(first.contact.normal("lt"), -1e-3 * first.contact.normal("rh"))
        self.assertGreater(first.contact.friction_margins()["right_sole"], 0.0)
        np.testing.assert_allclose(first.impulses, second.impulses, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(first.v_plus, second.v_plus, rtol=1e-9, atol=1e-12)

    def test_flat_foot_drop_stops_only_the_sole(self):
        """Standing, left foot down, right sole dropping flat at 0.3 m/s onto the ground: the ground spring lets the body go on, so the impulse is exactly the
        sole's momentum, shared by heel and toe; nothing pulls; no point of either sole moves."""
        q = MODEL.positions(q_z=HIP_HEIGHT)
        v = dd.constrained_velocity(MODEL, ("lh", "lt"), q, MODEL.positions(q_z=-0.3))
        contacts = ("lh", "lt", "rh", "rt")
        hit = dd.impact(MODEL, contacts, q, v)
        sole_mass = MODEL.plant.GetBodyByName("right_sole").default_mass()
        self.assertAlmostEqual(hit.contact.normal("rh") + hit.contact.normal("rt"), 0.3 * sole_mass, places=9)
        self.assertGreater(min(hit.contact.normal("rh"), hit.contact.normal("rt")), 0.0)
        self.assertLess(np.abs(MODEL.contact_jacobian(q, contacts) @ hit.v_plus).max(), 1e-9)
        D = MODEL.mass_matrix(q)
        self.assertLess(hit.v_plus @ D @ hit.v_plus, v @ D @ v)
        np.testing.assert_allclose(hit.impulses, dd.impact_by_projection(MODEL, contacts, q, v).impulses, atol=1e-12)


class DomainSequenceTest(unittest.TestCase):
    def test_unactuated_walker_started_in_rhs(self):
        """Unactuated, started at right heel strike moving forward at ~1 m/s. Physics: the limp
        prosthesis ankle lets the right foot slap down, so the right toe strikes first (rhs → rts,
        ~0.068 s — the ankle drive's reflected inertia slows the slap — lt released as the cycle
        prescribes); the body then pitches over the flat foot and the heel unloads (rts → rhl,
        ~0.150 s). Nothing else happens by 0.3 s.

        What the cycle does not capture without push-off torque: the left toe released at the
        toe strike was still loaded (kept in contact, its normal force would be positive), so
        once free it sinks into the ground — the paper's omitted toe-lift phase is not
        negligible for an unactuated walker. The test asserts that too."""
        q = heel_strike_pose(MODEL)
        q, v = dd.consistent_state(MODEL, WALK.domain("rhs"), q, MODEL.positions(q_x=1.0))
        sim, hybrid, context = simulator(MODEL, "rhs", q, v)
        sim.AdvanceTo(0.075)
        x = context.get_continuous_state_vector().CopyToVector()
        qa, va = x[:11], x[11:]
        self.assertEqual(hybrid.domain_name(context), "rts")
        self.assertLess(MODEL.contact_positions(qa, ("lt",))[0, 1], 0.0)
        kept = dd.solve_dynamics(MODEL, Domain("kept", ("rh", "rt", "lt")), qa, va, np.zeros(6))
        self.assertGreater(kept.contact.normal("lt"), 0.0)
        sim.AdvanceTo(0.3)
        log = hybrid.transitions(context)
        self.assertEqual([(t.source, t.target) for t in log], [("rhs", "rts"), ("rts", "rhl")])
        self.assertTrue(0.05 < log[0].time < 0.075 and 0.13 < log[1].time < 0.17, log)
        for t in log:  # guard localization, in m (height) and N (normal force)
            self.assertLessEqual(abs(t.guard_value), 1e-6, t)

    def test_guard_fires_at_the_crossing(self):
        """Just before the logged toe-strike time the toe is still above ground, in rhs."""
        q = heel_strike_pose(MODEL)
        q, v = dd.consistent_state(MODEL, WALK.domain("rhs"), q, MODEL.positions(q_x=1.0))
        sim, hybrid, context = simulator(MODEL, "rhs", q, v)
        sim.AdvanceTo(0.075)
        strike = hybrid.transitions(context)[0].time
        sim, hybrid, context = simulator(MODEL, "rhs", q, v)
        sim.AdvanceTo(strike - 1e-5)
        height = MODEL.contact_positions(context.get_continuous_state_vector().CopyToVector()[:11], ("rt",))[0, 1]
        self.assertEqual(hybrid.domain_name(context), "rhs")
        self.assertTrue(0.0 < height < 1e-4, height)



class ClockStrikeTest(unittest.TestCase):
    """A strike on the domain's clock (``HybridModel(clock_strikes=...)``): the domain ends when
    it has lasted its duration, counted from its entry, and the struck point is put on the ground."""

    def run_rhs(self, duration, entry_time=0.0, until=0.03):
        q = heel_strike_pose(MODEL)
        q, v = dd.consistent_state(MODEL, WALK.domain("rhs"), q, MODEL.positions(q_x=1.0))
        builder = DiagramBuilder()
        hybrid = builder.AddSystem(HybridModel(MODEL, WALK, {"rhs": duration}))
        sim = make_simulator(builder.Build(), accuracy=1e-7)
        context = hybrid.GetMyMutableContextFromRoot(sim.get_mutable_context())
        hybrid.get_input_port(0).FixValue(context, np.zeros(6))
        hybrid.set_state(context, q, v, "rhs", entry_time)
        sim.AdvanceTo(until)
        return hybrid, context

    def test_the_toe_strikes_on_the_clock_and_lands_on_the_ground(self):
        # The physical toe strike of this walker comes at ~0.044 s (DomainSequenceTest): the
        # clock ends rhs first, the toe still 1-2 cm up, and the reset puts it down.
        for duration, entry in ((0.02, 0.0), (0.02, -0.005)):
            hybrid, context = self.run_rhs(duration, entry)
            first = hybrid.transitions(context)[0]
            self.assertEqual((first.source, first.target), ("rhs", "rts"))
            self.assertAlmostEqual(first.time, entry + duration, delta=1e-8)
            self.assertEqual(hybrid.domain_name(context), "rts")
            q = context.get_continuous_state_vector().CopyToVector()[:11]
            np.testing.assert_allclose(MODEL.contact_positions(q, ("rh", "rt"))[:, 1], 0.0, atol=1e-9)

    def test_a_lift_cannot_go_on_the_clock(self):
        with self.assertRaisesRegex(ValueError, "only a strike"):
            HybridModel(MODEL, WALK, {"rts": 0.1})


class LockedSwingSpringTest(unittest.TestCase):
    """``six_domain_walk(lock_swing_springs=True)``: the gait NLP's swing-sole locks on the exact
    model (the stability certificate's option)."""

    def test_the_locks_are_the_gait_programs(self):
        from hzd_drake.collocation import GaitOptions, GaitProgram
        from hzd_drake.human_data import subject_data

        program = GaitProgram(SUBJECT, subject_data(1), GaitOptions(intervals=1))
        locked = six_domain_walk(lock_swing_springs=True)
        for dv in program.domains:
            self.assertEqual(dd.locked_indices(MODEL, locked.domain(dv.name)), dv.locks, dv.name)
            self.assertEqual(WALK.domain(dv.name).locked, ())

    def test_a_locked_spring_neither_accelerates_nor_keeps_its_rate_through_an_impact(self):
        locked = six_domain_walk(lock_swing_springs=True)
        rts = locked.domain("rts")  # left sole swinging
        spring = MODEL.index("q_ls")
        q, v = dd.consistent_state(MODEL, rts, heel_strike_pose(MODEL), RNG.normal(size=MODEL.num_positions))
        dyn = dd.solve_dynamics(MODEL, rts, q, v, RNG.normal(size=6))
        self.assertAlmostEqual(v[spring], 0.0, places=12)
        self.assertAlmostEqual(dyn.vdot[spring], 0.0, places=10)
        free = dd.solve_dynamics(MODEL, WALK.domain("rts"), q, v, np.zeros(6))
        self.assertGreater(abs(free.vdot[spring]), 1e-3)  # gravity sags a free sole
        # The impact that releases the left toe (rhs → rts) also stops its spring, and it is a
        # plastic impact: D (q̇⁺ − q̇⁻) = J_hᵀ Λ with the lock's row, and no energy gained.
        q = heel_strike_pose(MODEL)
        v_minus = dd.constrained_velocity(MODEL, ("lt",), q, RNG.normal(size=MODEL.num_positions))
        _, v_plus = dd.reset(MODEL, locked.outgoing("rhs"), rts, q, v_minus)
        self.assertAlmostEqual(v_plus[spring], 0.0, places=12)
        J = dd.constraint_jacobian(MODEL, q, rts.contacts, [spring])
        impulses = dd.impact(MODEL, rts.contacts, q, v_minus, [spring]).impulses
        D = MODEL.mass_matrix(q)
        np.testing.assert_allclose(D @ (v_plus - v_minus), J.T @ impulses, atol=1e-9)
        self.assertLessEqual(v_plus @ D @ v_plus, v_minus @ D @ v_minus)


if __name__ == "__main__":
    unittest.main()
