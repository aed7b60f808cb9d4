"""The human controller (``controllers.human``): its torques realize the commanded output
dynamics ÿ = −K_p y − K_d ẏ under eq. (1) with the prosthesis torque given — checked against the
independent ``domain_dynamics.solve_dynamics`` — and it never returns a non-finite or
out-of-bound torque."""

import unittest

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from hzd_drake import human_data as hd
from hzd_drake import ports
from hzd_drake.closed_loop import gait_state
from hzd_drake.controllers.gait import human_data_gait
from hzd_drake.controllers.human import HumanControl, HumanController, HumanStatus, human_task
from hzd_drake.domain_dynamics import solve_dynamics
from hzd_drake.gait import load_shipped_gait
from hzd_drake.hybrid import six_domain_walk
from hzd_drake.model import Model
from hzd_drake.subject import REFERENCE_SUBJECTS

SUBJECT = REFERENCE_SUBJECTS[1]


class Fixture(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.model = Model(SUBJECT)
        cls.gait = human_data_gait(SUBJECT, hd.subject_data(1))
        cls.control = HumanControl(cls.model, cls.gait)
        cls.system = six_domain_walk()


class OutputDynamics(Fixture):
    # Double support (lhs) and flat foot (rts) on the gait's Béziers at the nominal rate (the
    # human's clock), at phases and prosthesis torques where no bound or contact condition is
    # active (so the exact solution is the command).
    CASES = (("lhs", 0.5, (-20.0, 20.0)), ("lhs", 0.3, (0.0, 0.0)), ("rts", 0.5, (-20.0, 20.0)))

    def test_torques_realize_the_commanded_output_accelerations(self):
        c = self.control.config
        for domain, tau, u_p in self.CASES:
            with self.subTest(domain=domain, tau=tau, u_p=u_p):
                q, v = gait_state(self.model, self.gait, domain, tau)
                index = ports.DOMAIN_NAMES.index(domain)
                t = tau * self.gait.duration[domain]  # the human's clock at that phase
                command = self.control.tick(np.concatenate([q, v]), index, t, u_p)
                self.assertEqual(command.status, HumanStatus.EXACT)
                dyn = solve_dynamics(self.model, self.system.domain(domain), q, v, np.concatenate([command.torque, u_p]))
                task = command.task
                commanded = -c.k_p * task.y - c.k_d * task.ydot
                np.testing.assert_allclose(task.J @ dyn.vdot + task.drift, commanded, rtol=1e-7, atol=1e-6)
                np.testing.assert_allclose(command.lam, dyn.lam, rtol=1e-7, atol=1e-5)
                self.assertTrue(np.all(np.abs(commanded) > 1e-3))  # a real command, not a trivial zero

    def test_joint_outputs_are_the_gaits_and_the_torso_replaces_the_stance_hip(self):
        """The three joint rows are the gait's y₂ rows (``DomainOutputs``), the fourth is q_pitch."""
        for domain, stance_hip in (("rhl", "theta_rh"), ("lts", "theta_lh")):
            task = human_task(domain)
            self.assertIn("q_pitch", task)
            self.assertNotIn(stance_hip, task)
            self.assertEqual(len(task), 4)
        q, v = gait_state(self.model, self.gait, "rhs", 0.25)
        reference = self.control.domains[0].reference  # the human-data gait: Béziers on the clock
        s = reference.outputs.evaluate(q, v, 0.0)
        task = reference.task(q, v, 0.0)
        for row, name in enumerate(human_task("rhs")):
            if name == "q_pitch":
                self.assertEqual(task.y[row], q[self.model.index("q_pitch")])
            else:
                self.assertEqual(task.y[row], s.y2[reference.outputs.names[1].index(name)])


class OptimizedGait(unittest.TestCase):
    """On the shipped gait the human task runs on its node trajectory: zero at every node, and
    where the exact solution is feasible the torques the tick computes are the gait's own (the
    NLP's), through an independent KKT solve. Not at a domain's last node (its torque jumps into
    the impact), and not where the gait itself has a contact at zero load (the exact solution
    then dips just below λ_z = 0 and the QP path takes over)."""

    def test_the_gait_is_the_task_and_its_torques_the_ticks(self):
        for number in (1, 2):
            subject = REFERENCE_SUBJECTS[number]
            gait = load_shipped_gait(number)
            control = HumanControl(Model(subject), gait)
            exact = total = 0
            for index, name in enumerate(ports.DOMAIN_NAMES):
                d = gait.domains[name]
                for k in range(len(d.t) - 1):
                    command = control.tick(np.concatenate([d.q[k], d.v[k]]), index, d.t[k], d.u[k, 4:])
                    total += 1
                    with self.subTest(subject=number, domain=name, node=k):
                        np.testing.assert_allclose(command.task.y, 0.0, atol=1e-9)
                        np.testing.assert_allclose(command.task.ydot, 0.0, atol=1e-7)
                        self.assertEqual(command.status, HumanStatus.EXACT)
                        exact += 1
                        # Exact in double support (rhs, lhs); with a sole in the air within a few N·m
                        # (here ≤ 4.1), where the NLP holds the swinging sole's spring at rest
                        # (collocation docstring) and this controller's model leaves it free.
                        atol = 1e-6 * (1 + np.abs(d.u[k, :4]).max()) if name in ("rhs", "lhs") else 5.0
                        np.testing.assert_allclose(command.torque, d.u[k, :4], atol=atol)
            self.assertEqual(exact, total)


class Safety(Fixture):
    def assert_safe(self, command):
        self.assertEqual(command.torque.shape, (4,))
        self.assertTrue(np.all(np.isfinite(command.torque)))
        self.assertTrue(np.all(np.abs(command.torque) <= self.control.u_max))

    def test_bad_inputs_give_bounded_finite_torques(self):
        q, v = gait_state(self.model, self.gait, "rhs", 0.0)
        x = np.concatenate([q, v])
        bad = {
            "nan state": (np.full_like(x, np.nan), 0, 0.0, [0, 0]),
            "wrong size": (x[:5], 0, 0.0, [0, 0]),
            "huge velocity": (np.concatenate([q, 1e6 * np.ones_like(v)]), 0, 0.0, [0, 0]),
            "unknown domain": (x, 7, 0.0, [0, 0]),
            "nan domain": (x, np.nan, 0.0, [0, 0]),
            "nan prosthesis torque": (x, 0, 0.0, [np.nan, 0]),
            "nan time": (x, 4, np.nan, [0, 0]),
        }
        for name, args in bad.items():
            with self.subTest(name):
                command = self.control.tick(*args)
                self.assert_safe(command)
                self.assertEqual(command.status, HumanStatus.BAD_INPUT)

    def test_random_states_respect_the_bounds(self):
        rng = np.random.default_rng(1)
        q0, v0 = gait_state(self.model, self.gait, "rhs", 0.0)
        statuses = set()
        for k in range(60):
            q = q0 + rng.normal(scale=0.3, size=q0.size)
            v = v0 + rng.normal(scale=3.0, size=v0.size)
            command = self.control.tick(np.concatenate([q, v]), k % 6, rng.uniform(0, 0.3), rng.normal(scale=50, size=2))
            self.assert_safe(command)
            statuses.add(command.status)
        self.assertIn(HumanStatus.CONSTRAINED, statuses)  # the QP path was exercised


class System(Fixture):
    def test_leaf_system_outputs_the_tick(self):
        builder = DiagramBuilder()
        system = builder.AddSystem(HumanController(self.model, self.gait))
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        sub = system.GetMyContextFromRoot(context)
        q, v = gait_state(self.model, self.gait, "lhs", 0.5, at_rest=True)
        lhs, entry = ports.DOMAIN_NAMES.index("lhs"), -0.5 * self.gait.duration["lhs"]  # τ = 0.5 at t = 0
        for name, value in ((ports.STATE, np.concatenate([q, v])), ("true_domain", [lhs]),
                            ("true_domain_time", [entry]), (ports.PROSTHESIS_TORQUE, [-20.0, 20.0])):
            system.GetInputPort(name).FixValue(sub, value)
        state = system.EvalUniquePeriodicDiscreteUpdate(sub)
        sub.get_mutable_discrete_state().SetFrom(state)
        expected = self.control.tick(np.concatenate([q, v]), lhs, -entry, [-20.0, 20.0])
        np.testing.assert_allclose(system.GetOutputPort(ports.HUMAN_TORQUE).Eval(sub), expected.torque)
        self.assertEqual(system.GetOutputPort("human_status").Eval(sub)[0], float(expected.status))


if __name__ == "__main__":
    unittest.main()
