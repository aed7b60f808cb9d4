"""Physics of the plants built from the URDFs, against independent computations."""

import unittest

import numpy as np

from hzd_drake.body import body_plan
from hzd_drake.contact_plant import build_contact_diagram, ground_force, simulate_passive
from hzd_drake.model import CONTACT_POINTS, Model
from hzd_drake.render import standing_positions
from hzd_drake.subject import REFERENCE_SUBJECTS, Subject

RNG = np.random.default_rng(7)


def random_state(model, scale=0.6):
    q = RNG.uniform(-scale, scale, model.num_positions)
    v = RNG.uniform(-2.0, 2.0, model.num_positions)
    return q, v


class ModelTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.model = Model(REFERENCE_SUBJECTS[1])
        cls.subsystem = Model(REFERENCE_SUBJECTS[1], subsystem=True)

    def test_counts_and_names(self):
        m = self.model
        self.assertEqual(m.num_positions, 11)
        self.assertEqual(m.actuator_names(), ["left_hip", "left_knee", "left_ankle", "right_hip",
                                              "prosthesis_knee", "prosthesis_ankle"])
        self.assertEqual(sorted(m.index(c.paper) for c in m.coordinates), list(range(11)))
        self.assertEqual(self.subsystem.num_positions, 5)

    def test_total_mass_is_the_budget(self):
        budget = body_plan(REFERENCE_SUBJECTS[1]).budget
        self.assertAlmostEqual(self.model.total_mass(), budget.total_kg, places=6)
        self.assertAlmostEqual(self.subsystem.total_mass(), 5.95, places=9)

    def test_mass_matrix_symmetric_positive_definite(self):
        for model in (self.model, self.subsystem):
            for _ in range(20):
                q, _ = random_state(model)
                D = model.mass_matrix(q)
                np.testing.assert_allclose(D, D.T, atol=1e-12)
                self.assertGreater(np.linalg.eigvalsh(D).min(), 1e-6)

    def test_gravity_is_minus_the_gradient_of_potential_energy(self):
        m = self.model
        plant = m.plant
        g = -plant.gravity_field().gravity_vector()[2]

        def height_energy(q):  # independent of CalcPotentialEnergy: total mass × g × CoM height
            return m.total_mass() * g * plant.CalcCenterOfMassPositionInWorld(m.set_state(q))[2]

        for _ in range(5):
            q, _ = random_state(m)
            h = 1e-6
            grad = np.array([(height_energy(q + h * e) - height_energy(q - h * e)) / (2 * h) for e in np.eye(len(q))])
            np.testing.assert_allclose(m.gravity(q), -grad, atol=1e-5)

    def test_potential_energy_includes_the_ground_springs(self):
        m = self.model
        q = m.positions(q_rs=0.01, q_ls=-0.02)
        spring = 0.5 * 60000.0 * (0.01**2 + 0.02**2)
        g = -m.plant.gravity_field().gravity_vector()[2]
        gravity_energy = m.total_mass() * g * m.plant.CalcCenterOfMassPositionInWorld(m.set_state(q))[2]
        self.assertAlmostEqual(m.potential_energy(q), gravity_energy + spring, places=6)

    def test_forward_dynamics_matches_the_plant(self):
        m = self.model
        B = m.actuation_matrix()
        for _ in range(5):
            q, v = random_state(m)
            u = RNG.uniform(-50, 50, B.shape[1])
            context = m.set_state(q, v)
            m.plant.get_actuation_input_port().FixValue(context, u)
            vdot = m.plant.EvalTimeDerivatives(context).CopyToVector()[m.num_positions:]
            np.testing.assert_allclose(m.mass_matrix(q) @ vdot + m.bias(q, v), B @ u, atol=1e-8)
        m.plant.get_actuation_input_port().FixValue(m.context, np.zeros(B.shape[1]))

    def test_contact_jacobian_and_bias_acceleration_by_finite_differences(self):
        m = self.model
        names = ["rt", "lh", "lt"]
        for _ in range(5):
            q, v = random_state(m)
            h = 1e-6
            J = m.contact_jacobian(q, names)
            fd = (m.contact_positions(q + h * v, names) - m.contact_positions(q - h * v, names)).ravel() / (2 * h)
            np.testing.assert_allclose(J @ v, fd, atol=1e-7)
            Jdot_v = (m.contact_jacobian(q + h * v, names) - m.contact_jacobian(q - h * v, names)) @ v / (2 * h)
            np.testing.assert_allclose(m.contact_jdot_v(q, v, names), Jdot_v, atol=1e-5)

    def test_standing_pose_has_level_pelvis_and_flat_feet(self):
        # Both soles flat on z = 0 with every joint at zero and the base pitch level: the shoe
        # lift has evened the legs exactly.
        for subject in (*REFERENCE_SUBJECTS.values(), Subject(1.25, 35.0, "female"), Subject(2.15, 120.0, "male")):
            with self.subTest(subject=subject):
                model = Model(subject)
                q = standing_positions(model)
                self.assertEqual(q[model.index("q_pitch")], 0.0)
                np.testing.assert_allclose(model.contact_positions(q, CONTACT_POINTS)[:, 1], 0.0, atol=1e-12)
                self.assertGreaterEqual(body_plan(subject).dimensions["shoe_lift_m"], 0.0)

    def test_energy_is_conserved_in_flight_without_damping(self):
        # No ground, no damping, no input: gravity and springs are conservative.
        from pydrake.systems.analysis import Simulator

        m = Model(REFERENCE_SUBJECTS[2], damped=False)
        q, v = random_state(m, 0.3)
        context = m.set_state(q, v)
        simulator = Simulator(m.plant, context)
        simulator.get_mutable_integrator().set_target_accuracy(1e-7)
        energy = lambda: m.plant.CalcKineticEnergy(context) + m.plant.CalcPotentialEnergy(context)
        e0 = energy()
        simulator.AdvanceTo(0.2)
        drift = abs(energy() - e0)
        self.assertLess(drift, 1e-6 * max(1.0, abs(e0)), f"energy drift {drift} J of {e0} J")

    def test_drives_add_their_reflected_inertia_to_the_prosthesis_joints_only(self):
        """The URDF's ``drake:rotor_inertia`` against a plant of the same URDF without it: the
        mass matrices differ by N² J_rotor on the prosthesis knee and ankle diagonal, nothing else."""
        import re

        from pydrake.multibody.parsing import Parser
        from pydrake.multibody.plant import MultibodyPlant

        from hzd_drake.prosthesis import AMPRO3

        for model in (self.model, self.subsystem):
            bare = MultibodyPlant(0.0)
            Parser(bare).AddModelsFromString(re.sub(r"<drake:rotor_inertia[^>]*/>", "", model.urdf_text), "urdf")
            bare.Finalize()
            q, _ = random_state(model)
            context = bare.CreateDefaultContext()
            bare.SetPositions(context, q)
            extra = model.mass_matrix(q) - bare.CalcMassMatrix(context)
            expected = np.zeros_like(extra)
            for joint in ("theta_pk", "theta_pa"):
                expected[model.index(joint), model.index(joint)] = AMPRO3.reflected_inertia_kgm2
            np.testing.assert_allclose(extra, expected, atol=1e-12)
            self.assertGreater(AMPRO3.reflected_inertia_kgm2, 0.0)

    def test_socket_reaction_in_free_fall_is_zero(self):
        # At rest, springs unloaded, no input: everything falls together and the weld carries
        # no force — whatever the posture.
        q, _ = random_state(self.model)
        q[[self.model.index("q_rs"), self.model.index("q_ls")]] = 0.0
        context = self.model.set_state(q)
        np.testing.assert_allclose(self.model.socket_reaction(context), 0.0, atol=1e-9)


class StandingContactTest(unittest.TestCase):
    def test_locked_model_stands_and_ground_carries_its_weight(self):
        run = simulate_passive(REFERENCE_SUBJECTS[1], duration=1.0, locked=True)
        self.assertFalse(run.fell)
        self.assertAlmostEqual(run.ground_force[-1] / run.weight, 1.0, delta=0.005)
        # Static sag on two 60 000 N/m springs (plus the stiff sole spheres).
        sag = run.hip_height[0] - run.hip_height[-1]
        self.assertAlmostEqual(sag, run.weight / (2 * 60000.0), delta=1.5e-3)

    def test_socket_reaction_carries_the_prosthesis_side_load(self):
        # Free body of everything below the socket weld (prosthesis and right sole), at rest:
        # F_f + ground force on the right sole − weight below = 0.
        from pydrake.systems.analysis import Simulator

        cd = build_contact_diagram(REFERENCE_SUBJECTS[2])
        plant = cd.model.plant
        simulator = Simulator(cd.diagram)
        context = cd.plant_context(simulator.get_mutable_context())
        plant.SetPositions(context, standing_positions(cd.model))
        for name in cd.model.actuator_names():
            plant.GetJointByName(name).Lock(context)
        simulator.AdvanceTo(1.5)
        below = ("prosthesis_socket", "prosthesis_shank", "prosthesis_foot", "right_sole")
        weight_below = 9.81 * sum(plant.GetBodyByName(n).default_mass() for n in below)
        ground = ground_force(plant, context, below)
        f_x, f_z, _ = cd.model.socket_reaction(context)  # socket frame = world frame when upright
        self.assertGreater(ground[1], 100.0)  # the prosthesis side does carry load
        self.assertAlmostEqual(f_z + ground[1] - weight_below, 0.0, delta=0.5)
        self.assertAlmostEqual(f_x + ground[0], 0.0, delta=0.5)

    def test_unactuated_model_collapses(self):
        self.assertTrue(simulate_passive(REFERENCE_SUBJECTS[1], duration=1.0).fell)
