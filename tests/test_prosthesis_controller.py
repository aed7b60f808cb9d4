"""The prosthesis controllers of paper §IV–§V on states of a human-data gait and of the shipped
optimized gait: the ID-CLF-QP's
solution against the subsystem dynamics (eq. (2)), the CLF inequality, its KKT conditions and a
second solver; the paper's claim that on the gait the QP returns the gait's torques; the force
maps; the Drake system."""

import unittest

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from hzd_drake import human_data as hd
from hzd_drake import ports
from hzd_drake.controllers import (
    GROUND_FORCE_X,
    ContactSet,
    Memory,
    ProsthesisControl,
    ProsthesisController,
    Status,
    controller_outputs,
    human_data_gait,
    load_config,
    prosthesis_contacts,
    sensor_vectors,
    surface_state,
)
from hzd_drake.model import Model
from hzd_drake.prosthesis import AMPRO3
from hzd_drake.subject import reference_subject

MODEL = Model(reference_subject(1), subsystem=True)
GAIT = human_data_gait(MODEL.subject, hd.subject_data(1))
CONFIG = load_config()
STANCE = ("rhs", "rts", "rhl", "lhs")
TAUS = (0.1, 0.5, 0.9)
CONTROL = {mode: ProsthesisControl(MODEL, GAIT, mode) for mode in ("sensor", "no-sensor")}
LOAD_CELL = np.array([20.0, -450.0, 3.0])
EPS_ABS = 1e-7  # OSQP's absolute tolerance (id_clf_qp.make_solver): bounds and rows hold to it


def index(domain):
    return ports.DOMAIN_NAMES.index(domain)


def insole_for(domain, total=450.0):
    """Plausible insole readings: the load split between the domain's prosthesis contacts."""
    contacts = ContactSet(MODEL, prosthesis_contacts(domain))
    return contacts.insole(np.full(contacts.z_rows.size, total / max(1, contacts.z_rows.size)))


def perturbed(domain, tau, seed):
    """A gait state pushed off the surface (y ≠ 0), as encoders and IMU."""
    q, v, t = surface_state(MODEL, GAIT, domain, tau)
    encoders, imu = sensor_vectors(MODEL, q, v)
    rng = np.random.default_rng(seed)
    return encoders + rng.normal(scale=[0.05, 0.05, 0.5, 0.5]), imu + rng.normal(scale=[0.02, 0.2, 0.1, 0.1]), t


def solve(control, domain, encoders, imu, t, load_cell=LOAD_CELL, insole=None):
    insole = insole_for(domain) if insole is None else insole
    command = control.tick(t, encoders, imu, load_cell, insole, index(domain), Memory(index(domain), 0.0, 0))
    return command, control.last


class GaitHelperTest(unittest.TestCase):
    def test_surface_states_are_on_the_zero_dynamics(self):
        for domain in ports.DOMAIN_NAMES:
            out = controller_outputs(MODEL, GAIT, domain)
            for tau in TAUS:
                q, v, t = surface_state(MODEL, GAIT, domain, tau)
                s = out.evaluate(q, v, t)
                with self.subTest(domain=domain, tau=tau):
                    self.assertAlmostEqual(s.tau, tau, places=12)
                    self.assertGreater(s.tau_dot, 0.0)
                    self.assertLess(np.abs(s.y).max(), 1e-12)
                    self.assertLess(np.abs(s.y2_dot).max(), 1e-12)
                    contacts = prosthesis_contacts(domain)
                    if contacts:  # the stance foot's contacts are still
                        self.assertLess(np.abs(MODEL.contact_jacobian(q, contacts) @ v).max(), 1e-12)

    def test_phase_ranges_increase(self):
        for domain, (start, end) in GAIT.phase_range.items():
            self.assertLess(start, end, domain)


class ForceMapTest(unittest.TestCase):
    def test_socket_jacobian_is_drakes_spatial_jacobian_of_the_socket_frame(self):
        plant, context = MODEL.plant, MODEL.plant.CreateDefaultContext()
        socket = plant.GetFrameByName("prosthesis_socket")
        for seed in range(3):
            q, v, _ = surface_state(MODEL, GAIT, "rts", 0.3 * seed)
            q[MODEL.index("qbar_pitch")] += 0.4 * seed
            plant.SetPositions(context, q)
            # Rows (ω, v) of the socket origin, expressed in the socket frame.
            J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, socket, np.zeros(3), plant.world_frame(), socket)
            expected = np.vstack([J[3], J[5], -J[1]])  # f_x, f_z, moment about −y
            terms = ContactSet(MODEL, ("rh",)).terms(MODEL, q, v)
            np.testing.assert_allclose(terms.Jf, expected, atol=1e-12)

    def test_terms_match_the_models_dynamics(self):
        contacts = ContactSet(MODEL, ("rh", "rt"))
        q, v, _ = surface_state(MODEL, GAIT, "rts", 0.4)
        v = v + 0.3
        terms = contacts.terms(MODEL, q, v)
        np.testing.assert_allclose(terms.D, MODEL.mass_matrix(q), atol=1e-12)
        np.testing.assert_allclose(terms.H, MODEL.bias(q, v), atol=1e-10)
        rows = [0, 1, 3]  # rh (x, z), rt z: domain_dynamics.constraint_rows
        np.testing.assert_allclose(terms.Jh, MODEL.contact_jacobian(q, ("rh", "rt"))[rows], atol=1e-12)
        np.testing.assert_allclose(terms.Jh_dot_v, MODEL.contact_jdot_v(q, v, ("rh", "rt"))[rows], atol=1e-10)

    def test_insole_moment_of_a_toe_load_is_its_arm_times_the_force(self):
        contacts = ContactSet(MODEL, ("rh", "rt"))
        arm = MODEL.plant.GetFrameByName("rt").GetFixedPoseInBodyFrame().translation()[0]
        np.testing.assert_allclose(contacts.insole([0.0, 300.0]), [300.0, arm * 300.0])
        np.testing.assert_allclose(contacts.z_forces(contacts.insole([120.0, 300.0])), [120.0, 300.0])
        np.testing.assert_allclose(ContactSet(MODEL, ("rt",)).z_forces([250.0, 9.0]), [250.0])


def kkt_residuals(solution):
    """(stationarity, primal, complementarity, dual feasibility) of the QP from its data and Drake's
    duals (∇f = Σ y_i ∇g_i; y ≥ 0 on an active lower bound, ≤ 0 on an active upper bound, so ≤ 0
    on the CLF row A_in x ≤ b_in; the bounds' signs are in the complementarity's slack)."""
    d, x = solution.data, solution.x
    y_eq, y_in, y_box = solution.duals()
    stationarity = d.hessian @ x + d.gradient - d.A_eq.T @ y_eq - d.A_in.T @ y_in - y_box
    scale = 1.0 + np.abs(d.gradient).max()
    primal = max(np.abs(d.A_eq @ x - d.b_eq).max(), max(0.0, (d.A_in @ x - d.b_in).max()),
                 max(0.0, (d.lower - x).max()), max(0.0, (x - d.upper).max()))
    finite = np.isfinite(d.lower) | np.isfinite(d.upper)
    slack = np.minimum(np.abs(x - np.where(y_box > 0, d.lower, d.upper)), 1e6)
    complementarity = max(np.abs(y_in * (d.A_in @ x - d.b_in)).max(), np.abs(y_box * slack)[finite].max(initial=0.0))
    # Relative to the multipliers: an active bound with dual ρ = 100 (ζ ≥ 0) and OSQP's 1e-7
    # primal tolerance give 1e-5 in absolute terms.
    dual_scale = 1.0 + max(np.abs(y_in).max(), np.abs(y_box).max())
    return (np.abs(stationarity).max() / scale, primal, complementarity / dual_scale,
            max(0.0, y_in.max()) / dual_scale)


class IdClfQpTest(unittest.TestCase):
    def cases(self):
        for mode, control in CONTROL.items():
            for domain in ports.DOMAIN_NAMES:
                for seed, tau in enumerate(TAUS):
                    yield mode, control, domain, perturbed(domain, tau, seed)

    def test_solution_satisfies_the_subsystem_dynamics_and_the_clf_inequality(self):
        for mode, control, domain, (encoders, imu, t) in self.cases():
            command, (s, solution, terms) = solve(control, domain, encoders, imu, t)
            with self.subTest(mode=mode, domain=domain, t=t):
                self.assertEqual(command.status, Status.OK)
                self.assertTrue(solution.success)
                np.testing.assert_allclose(command.torque, solution.u)
                # Eq. (2) rebuilt from the terms: D q̈ + H = B u + J_hᵀ λ + J_fᵀ F_f.
                lam = np.zeros(terms.Jh.shape[0])
                qp = control.domains[index(domain)].qp
                lam[qp.free_rows] = solution.lam
                if mode == "sensor":
                    lam[qp.contacts.z_rows] = qp.contacts.z_forces(insole_for(domain))
                    ff = LOAD_CELL
                else:
                    ff = np.zeros(3)
                residual = terms.D @ solution.qdd + terms.H - MODEL.actuation_matrix() @ solution.u - terms.Jh.T @ lam - terms.Jf.T @ ff
                self.assertLess(np.abs(residual).max(), 1e-8)
                # CLF: L_F V + L_G V (J̇_y q̇ + J_y q̈) ≤ −(γ/ε) V + ζ.
                clf = control.domains[index(domain)].clf
                xi = clf.xi(s.y1, s.y2, s.y2_dot)
                v_dot = clf.LfV(xi) + clf.LgV(xi) @ (s.Jdot_v + s.J @ solution.qdd)
                self.assertLessEqual(v_dot, -clf.rate * clf.V(xi) + solution.zeta + 1e-6 * (1 + abs(v_dot)))
                self.assertGreaterEqual(solution.zeta, -EPS_ABS)
                self.assertTrue(np.all(np.abs(solution.u) <= MODEL.effort_limits() + 1e-9))

    def test_kkt_conditions_hold_with_the_solvers_duals(self):
        worst, active = np.zeros(4), 0
        for mode, control, domain, (encoders, imu, t) in self.cases():
            _, (_, solution, _) = solve(control, domain, encoders, imu, t)
            worst = np.maximum(worst, kkt_residuals(solution))
            active += bool(solution.duals()[1].min() < -1e-3)
        stationarity, primal, complementarity, dual = worst
        self.assertLess(stationarity, 1e-6)
        self.assertLess(primal, EPS_ABS)
        self.assertLess(complementarity, 1e-6)
        self.assertLess(dual, 1e-8)
        self.assertGreater(active, 0)  # the CLF row binds in some cases, so its dual's sign is tested

    def test_a_faster_clf_binds_in_every_domain_with_the_kkt_conditions(self):
        """With the CLF's rate ×10/3 (ε 0.03) its row is active in every domain at some perturbed
        state; there too the KKT conditions hold, the row's multiplier ≤ 0, and the bounds within
        OSQP's tolerance, which is relative to the rows' size (ε_abs + ε_rel · |A x|)."""
        control = ProsthesisControl(MODEL, GAIT, "sensor", CONFIG.replace(clf_epsilon=0.03))
        for domain in ports.DOMAIN_NAMES:
            active = 0
            for seed, tau in enumerate(TAUS):
                _, (_, solution, _) = solve(control, domain, *perturbed(domain, tau, seed))
                stationarity, primal, complementarity, dual = kkt_residuals(solution)
                d = solution.data
                size = 1.0 + np.abs(d.b_in).max() + (np.abs(d.A_in) @ np.abs(solution.x)).max()
                with self.subTest(domain=domain, tau=tau):
                    self.assertLess(stationarity, 1e-6)
                    self.assertLess(primal, EPS_ABS * size)
                    self.assertLess(complementarity, 1e-5)
                    self.assertLess(dual, 1e-8)
                active += bool(solution.duals()[1].min() < -1e-3)
            self.assertGreater(active, 0, domain)

    def test_a_second_solver_and_a_rebuilt_program_give_the_same_solution(self):
        others = {(mode, kind): ProsthesisControl(MODEL, GAIT, mode, **kw)
                  for mode in CONTROL for kind, kw in (("clarabel", {"solver": "clarabel"}), ("rebuilt", {"persistent": False}))}
        for mode, control, domain, (encoders, imu, t) in self.cases():
            _, (_, reference, _) = solve(control, domain, encoders, imu, t)
            for kind in ("clarabel", "rebuilt"):
                _, (_, other, _) = solve(others[mode, kind], domain, encoders, imu, t)
                with self.subTest(mode=mode, domain=domain, kind=kind):
                    scale = 1.0 + np.abs(reference.x[:-1]).max()
                    np.testing.assert_allclose(other.x[:-1], reference.x[:-1], atol=1e-5 * scale)


class InverseDynamicsOnTheGaitTest(unittest.TestCase):
    """§IV's promise, tested fairly: on the zero dynamics (y = ẏ = 0) the QP asks for
    (ẏ₁, ÿ₂) = ν_pd, and ν_pd = −k_ya ẏ₂ᵃ there, not 0, unless k_ya = 0. So the torque the QP must
    return is the inverse-dynamics torque of the acceleration q̈* that realizes ν_pd and keeps
    the stance contacts still (J_c q̈* + J̇_c q̇ = μ), with the sensors reporting forces
    consistent with eq. (2) for q̈*: pick the GRFs, then (u*, F_f) solve eq. (2) uniquely
    ([B̄ J̄_fᵀ] is square and invertible). With k_ya = 0 (and v^d_hip the gait's) ν_pd = 0 and u*
    is the gait's own torque — the paper's claim. The QP's answer differs from u* only by the
    Tikhonov term σW; the tolerance 1e-3 N·m (relative to 1 + |u*|) bounds that bias.
    """

    def check(self, control):
        for domain in ports.DOMAIN_NAMES:
            d = control.domains[index(domain)]
            for tau in TAUS:
                q, v, t = surface_state(MODEL, GAIT, domain, tau)
                s = d.outputs.evaluate(q, v, t)
                terms = d.contacts.terms(MODEL, q, v)
                Jc = np.vstack([s.J, CONFIG.holonomic_weight * terms.Jh])
                mu = np.concatenate([d.nu_pd(s, control.config), np.zeros(terms.Jh.shape[0])])
                target = mu - np.concatenate([s.Jdot_v, CONFIG.holonomic_weight * terms.Jh_dot_v])
                qdd, *_ = np.linalg.lstsq(Jc, target, rcond=None)
                lam = np.zeros(terms.Jh.shape[0])
                lam[d.contacts.x_rows] = 25.0
                lam[d.contacts.z_rows] = 500.0 / max(1, d.contacts.z_rows.size)
                square = np.hstack([MODEL.actuation_matrix(), terms.Jf.T])
                u_true, F_f = np.split(np.linalg.solve(square, terms.D @ qdd + terms.H - terms.Jh.T @ lam), [2])
                encoders, imu = sensor_vectors(MODEL, q, v)
                command, _ = solve(control, domain, encoders, imu, t, F_f, d.contacts.insole(lam[d.contacts.z_rows]))
                with self.subTest(domain=domain, tau=tau):
                    self.assertTrue(np.all(np.abs(u_true) < MODEL.effort_limits()))
                    self.assertLess(np.abs(Jc @ qdd - target).max(), 1e-9)  # q̈* realizes μ exactly
                    self.assertEqual(command.status, Status.OK)
                    np.testing.assert_allclose(command.torque, u_true, atol=1e-3 * (1 + np.abs(u_true).max()))

    def test_torques_are_the_inverse_dynamics_of_nu_pd(self):
        self.check(CONTROL["sensor"])

    def test_with_k_ya_zero_the_torques_are_the_gaits_own(self):
        self.check(ProsthesisControl(MODEL, GAIT, "sensor", CONFIG.replace(k_ya=0.0)))


class DrakeSystemTest(unittest.TestCase):
    def test_ports_rate_and_piecewise_constant_torque(self):
        q, v, t = surface_state(MODEL, GAIT, "rhl", 0.5)
        encoders, imu = sensor_vectors(MODEL, q, v)
        builder = DiagramBuilder()
        # Constant encoders under a turning thigh are what the stuck-encoder watchdog catches: off here.
        config = CONFIG.replace(stuck_encoder_ticks=0)
        controller = builder.AddSystem(ProsthesisController(MODEL, GAIT, "sensor", config))
        values = {ports.ENCODERS: encoders, ports.IMU: imu, ports.LOAD_CELL: LOAD_CELL,
                  ports.INSOLE: insole_for("rhl"), ports.DOMAIN: [index("rhl")]}
        for name, value in values.items():
            source = builder.AddSystem(ConstantVectorSource(np.asarray(value, float)))
            builder.Connect(source.get_output_port(), controller.GetInputPort(name))
        logger = LogVectorOutput(controller.GetOutputPort(ports.PROSTHESIS_TORQUE), builder, publish_period=0.001)
        force_x = LogVectorOutput(controller.GetOutputPort(GROUND_FORCE_X), builder, publish_period=0.001)
        for name in ("qp_status", "clf_value", "fault_count", GROUND_FORCE_X):
            self.assertEqual(controller.GetOutputPort(name).size(), 1)
        simulator = Simulator(builder.Build())
        simulator.AdvanceTo(0.05)
        log = logger.FindLog(simulator.get_context())
        self.assertAlmostEqual(controller.period, 1.0 / 111.0)
        torque = log.data()
        self.assertTrue(np.all(np.isfinite(torque)))
        # Constant inputs: the same command every tick after the first (rhl's τ is state-based).
        direct = ProsthesisControl(MODEL, GAIT, "sensor", config).tick(0.0, encoders, imu, LOAD_CELL, insole_for("rhl"), index("rhl"))
        np.testing.assert_allclose(torque[:, -1], direct.torque, atol=1e-6)
        self.assertTrue(np.isfinite(direct.ground_force_x))
        self.assertAlmostEqual(force_x.FindLog(simulator.get_context()).data()[0, -1], direct.ground_force_x, delta=1e-6)
        # Piecewise constant: changes only at multiples of the period.
        changes = log.sample_times()[1:][np.any(np.diff(torque, axis=1) != 0, axis=0)]
        np.testing.assert_allclose(np.mod(changes + 1e-4, controller.period), 1e-4, atol=2e-3)

    def test_time_based_domain_phase_runs_from_the_domain_entry(self):
        control = ProsthesisControl(MODEL, GAIT, "pd")
        q, v, t = surface_state(MODEL, GAIT, "lts", 0.5)
        encoders, imu = sensor_vectors(MODEL, q, v)
        first = control.tick(10.0, encoders, imu, LOAD_CELL, [0.0, 0.0], index("lts"), Memory(index("rhl"), 0.0, 0))
        self.assertEqual(first.memory.entry_time, 10.0)
        later = control.tick(10.0 + t, encoders, imu, LOAD_CELL, [0.0, 0.0], index("lts"), first.memory)
        self.assertEqual(later.memory.entry_time, 10.0)
        np.testing.assert_allclose(later.torque, 0.0, atol=1e-9)  # on the surface at τ = 0.5: y = ẏ = 0
        self.assertLess(later.clf_value, 1e-20)



class OptimizedGaitTest(unittest.TestCase):
    """On the shipped optimized gait's nodes, with the signals the prosthesis would sense there
    (``gait_signals``: F_f from the base rows of eq. (2), the insole from the gait's ground
    forces). With k_ya = 0 (``InverseDynamicsOnTheGaitTest``: otherwise ν_pd ≠ 0 on the zero
    dynamics) and the gait's v^d_hip the QP returns the gait's torques; the tolerance per node is
    the subsystem model's own mismatch there — the joint-row residual of eq. (2) with the gait's
    data (the device model folds the shoe sole and its spring into the foot) — plus 1 N·m.
    Perturbed node states: eq. (2), the CLF inequality and the KKT conditions hold."""

    @classmethod
    def setUpClass(cls):
        from hzd_drake.controllers.gait_signals import node_signals
        from hzd_drake.gait import load_shipped_gait

        cls.gait = load_shipped_gait(1)
        full = Model(reference_subject(1))
        cls.nodes = {d: node_signals(full, MODEL, cls.gait, d) for d in ports.DOMAIN_NAMES}

    def tick(self, control, domain, k, encoders=None, imu=None, nodes=None):
        n = (nodes or self.nodes)[domain]
        sensed_encoders, sensed_imu, load_cell, insole = n.sensors(k, control.model)
        memory = Memory(index(domain), -float(n.t[k]))  # entered t_k ago: the time-based τ
        encoders = sensed_encoders if encoders is None else encoders
        imu = sensed_imu if imu is None else imu
        return control.tick(0.0, encoders, imu, load_cell, insole, index(domain), memory), load_cell, insole

    def test_torques_on_the_gait_are_the_gaits_own(self):
        """Both subjects; subject 2's push-off peak sits on the ankle's bound (−160 N·m), where
        OSQP alone stopped short and the tick fell back to PD (the backup solver's case)."""
        from hzd_drake.controllers.gait_signals import node_signals
        from hzd_drake.gait import load_shipped_gait

        for number in (1, 2):
            subject = reference_subject(number)
            sub, full = Model(subject, subsystem=True), Model(subject)
            gait = self.gait if number == 1 else load_shipped_gait(2)
            nodes = self.nodes if number == 1 else {d: node_signals(full, sub, gait, d) for d in ports.DOMAIN_NAMES}
            control = ProsthesisControl(sub, gait, "sensor", CONFIG.replace(k_ya=0.0))
            joints = [sub.index(n) for n in ("theta_pk", "theta_pa")]
            gait_joints = [full.index(n) for n in ("theta_pk", "theta_pa")]
            for domain, n in nodes.items():
                for k in range(len(n.t)):
                    command, *_ = self.tick(control, domain, k, nodes=nodes)
                    error = np.abs(command.torque - n.torque[k])
                    # The QP's joint accelerations beside the gait's: the knee is an output; in rts
                    # the ankle is held only by the soft flat-foot rows (up to 46 rad/s² off).
                    dqdd = control.last[1].qdd[joints] - gait.domains[domain].a[k, gait_joints]
                    with self.subTest(subject=number, domain=domain, node=k):
                        self.assertEqual(command.status, Status.OK)
                        self.assertTrue(np.all(np.abs(dqdd) <= (8.0, 50.0)), dqdd)
                        # + 1 N·m: the Tikhonov terms σW bias the solution by up to 0.9 N·m where a
                        # contact carries almost nothing; + N²J_rotor |Δq̈|: the drives' inertia
                        # turns that acceleration difference into torque.
                        bound = np.abs(n.joint_residual[k]) + 1.0 + AMPRO3.reflected_inertia_kgm2 * np.abs(dqdd)
                        self.assertTrue(np.all(error <= bound), (error, n.joint_residual[k], dqdd))

    def test_the_qps_horizontal_ground_force_is_the_gaits(self):
        """λ̄_g,x (paper Fig. 6a), which no sensor measures, on the gait's nodes: the gait's own
        horizontal force on the prosthesis heel and toe, to within 3 % of its largest in the
        domain plus 1 N — the device model folds the shoe sole into the foot, and the sole's
        inertia is the rest (up to 5 N of 290 N, measured); zero in swing. A tick that falls
        back, and the PD mode, have none."""
        control = ProsthesisControl(MODEL, self.gait, "sensor", CONFIG.replace(k_ya=0.0))
        for domain, n in self.nodes.items():
            d = self.gait.domains[domain]
            rows = [i for i, (point, axis) in enumerate(d.lambda_rows) if axis == "x" and point in ("rh", "rt")]
            expected = d.lam[:, rows].sum(axis=1)
            for k in range(len(n.t)):
                command, *_ = self.tick(control, domain, k)
                with self.subTest(domain=domain, node=k):
                    self.assertLessEqual(abs(command.ground_force_x - expected[k]),
                                         0.03 * np.abs(expected).max(initial=0.0) + 1.0)
        encoders, imu, _, insole = self.nodes["rts"].sensors(0, MODEL)
        lost = control.tick(0.0, encoders, imu, [np.nan] * 3, insole, index("rts"))
        pd = ProsthesisControl(MODEL, self.gait, "pd").tick(0.0, encoders, imu, LOAD_CELL, insole, index("rts"))
        self.assertEqual(lost.status, Status.BAD_FORCE)
        self.assertTrue(np.isnan(lost.ground_force_x) and np.isnan(pd.ground_force_x))

    def test_without_its_qp_the_controller_gives_the_gaits_torque_plus_pd(self):
        """The QP modes' fallback (forces lost, or the QP failed) is the gait's torque at the
        tick's phase plus the PD baseline. With the load cell lost at each node the command is
        that node's torque plus what the PD controller commands on the same sensors; halfway
        between two nodes of a time-based domain, the mean of theirs. The phase is the one the
        tick computes from its sensors (state-based in rts and rhl)."""
        sensor, pd = (ProsthesisControl(MODEL, self.gait, mode) for mode in ("sensor", "pd"))
        u_max, lost = MODEL.effort_limits(), np.full(ports.LOAD_CELL_SIZE, np.nan)

        def both(domain, k, t_in_domain):
            encoders, imu, _, insole = self.nodes[domain].sensors(k, MODEL)
            memory = Memory(index(domain), -t_in_domain)
            return [c.tick(0.0, encoders, imu, lost, insole, index(domain), memory) for c in (sensor, pd)]

        for domain, n in self.nodes.items():
            for k in range(len(n.t)):
                fallback, baseline = both(domain, k, float(n.t[k]))
                with self.subTest(domain=domain, node=k):
                    self.assertEqual(fallback.status, Status.BAD_FORCE)
                    np.testing.assert_allclose(fallback.torque, np.clip(n.torque[k] + baseline.torque, -u_max, u_max),
                                               atol=1e-9)
        n = self.nodes["lts"]
        fallback, baseline = both("lts", 3, 0.5 * float(n.t[3] + n.t[4]))
        np.testing.assert_allclose(fallback.torque, 0.5 * (n.torque[3] + n.torque[4]) + baseline.torque, atol=1e-9)

    def test_the_impedance_mode_is_the_gaits_torque_plus_its_own_pd(self):
        """The "impedance" mode (not the paper's) commands at each node that node's torque plus
        the PD law on the same sensors with its own gains: computed here by the PD mode with
        those gains in place of the baseline's."""
        impedance = ProsthesisControl(MODEL, self.gait, "impedance")
        c = impedance.config
        self.assertNotEqual(c.impedance_gains, c.pd_gains)
        pd = ProsthesisControl(MODEL, self.gait, "pd", c.replace(pd_kp=c.impedance_kp, pd_kd=c.impedance_kd,
                                                                 pd_kv=c.impedance_kv))
        u_max, lost = MODEL.effort_limits(), np.full(ports.LOAD_CELL_SIZE, np.nan)
        for domain, n in self.nodes.items():
            for k in (0, len(n.t) // 2, len(n.t) - 1):
                encoders, imu, _, insole = n.sensors(k, MODEL)
                memory = Memory(index(domain), -float(n.t[k]))
                # No force sensor: a lost load cell changes nothing.
                command, baseline = (ctl.tick(0.0, encoders, imu, lost, insole, index(domain), memory)
                                     for ctl in (impedance, pd))
                with self.subTest(domain=domain, node=k):
                    self.assertEqual(command.status, Status.OK)
                    np.testing.assert_allclose(command.torque, np.clip(n.torque[k] + baseline.torque, -u_max, u_max),
                                               atol=1e-9)

    def test_the_impedance_mode_needs_the_gaits_nodes(self):
        with self.assertRaisesRegex(ValueError, "node trajectories"):
            ProsthesisControl(MODEL, human_data_gait(MODEL.subject, hd.subject_data(1)), "impedance")

    def test_the_gaits_phase_rises_node_by_node(self):
        """The fallback reads the gait's torque as a function of τ: τ must rise along the nodes."""
        for domain, n in self.nodes.items():
            out = controller_outputs(MODEL, self.gait, domain)
            tau = [out.phase.tau(q, t) for q, t in zip(n.q, n.t)]
            with self.subTest(domain=domain):
                self.assertTrue(np.all(np.diff(tau) > 0), np.round(tau, 3))

    def test_with_the_load_cell_measured_the_torque_moves_only_through_the_drives_inertia(self):
        """In swing (lts, lhl: no prosthesis contact), with F_f measured under the gait's torque
        u_g, the base rows of eq. (2) fix the base accelerations to the joint ones, so the QP's
        torque is u_g + M_s Δq̈ + r: M_s the Schur complement of the base block of D̄, Δq̈ the QP's
        joint accelerations minus the gait's, r the subsystem model's joint residual. M_s is
        N²J_rotor to within 5 %: the links add almost nothing, so a 100 rad/s² demand moves the
        torque by ~20 N·m per tick (docs/findings.md §5). Demands off the gait: a stiffer ν_pd at
        a shifted phase."""
        control = ProsthesisControl(MODEL, self.gait, "sensor", CONFIG.replace(k_p=400.0, k_d=40.0))
        rotor = AMPRO3.reflected_inertia_kgm2
        gait_joints = [Model(reference_subject(1)).index(n) for n in ("theta_pk", "theta_pa")]
        largest = 0.0
        for domain in ("lts", "lhl"):
            n = self.nodes[domain]
            for k in range(len(n.t)):
                encoders, imu, load_cell, insole = n.sensors(k, MODEL)
                memory = Memory(index(domain), -float(n.t[k]) - 0.03)
                command = control.tick(0.0, encoders, imu, load_cell, insole, index(domain), memory)
                _, solution, terms = control.last
                D = terms.D
                schur = D[3:, 3:] - D[3:, :3] @ np.linalg.solve(D[:3, :3], D[:3, 3:])
                dqdd = solution.qdd[3:] - self.gait.domains[domain].a[k, gait_joints]
                predicted = n.torque[k] + schur @ dqdd + n.joint_residual[k]
                largest = max(largest, np.abs(dqdd).max())
                with self.subTest(domain=domain, node=k):
                    self.assertEqual(command.status, Status.OK)
                    np.testing.assert_allclose(solution.u, predicted, atol=1e-5)
                    np.testing.assert_allclose(schur, rotor * np.eye(2), atol=0.05 * rotor)
        self.assertGreater(largest, 20.0)  # the demands are really off the gait

    def test_qp_on_perturbed_gait_states_keeps_dynamics_clf_and_kkt_and_a_second_solver_agrees(self):
        control = ProsthesisControl(MODEL, self.gait, "sensor")
        clarabel = ProsthesisControl(MODEL, self.gait, "sensor", solver="clarabel")
        rng = np.random.default_rng(4)
        for domain, n in self.nodes.items():
            for k in range(0, len(n.t), 4):
                encoders, imu, *_ = n.sensors(k, MODEL)
                encoders = encoders + rng.normal(scale=[0.05, 0.05, 0.5, 0.5])
                imu = imu + rng.normal(scale=[0.02, 0.2, 0.1, 0.1])
                self.tick(clarabel, domain, k, encoders, imu)
                command, load_cell, insole = self.tick(control, domain, k, encoders, imu)
                s, solution, terms = control.last
                other = clarabel.last[1]
                qp = control.domains[index(domain)].qp
                lam = np.zeros(terms.Jh.shape[0])
                lam[qp.free_rows] = solution.lam
                lam[qp.contacts.z_rows] = qp.contacts.z_forces(insole)
                residual = (terms.D @ solution.qdd + terms.H - MODEL.actuation_matrix() @ solution.u
                            - terms.Jh.T @ lam - terms.Jf.T @ load_cell)
                clf = control.domains[index(domain)].clf
                xi = clf.xi(s.y1, s.y2, s.y2_dot)
                v_dot = clf.LfV(xi) + clf.LgV(xi) @ (s.Jdot_v + s.J @ solution.qdd)
                stationarity, primal, complementarity, dual = kkt_residuals(solution)
                with self.subTest(domain=domain, node=k):
                    self.assertEqual(command.status, Status.OK)
                    self.assertLess(np.abs(residual).max(), 1e-8)
                    self.assertLessEqual(v_dot, -clf.rate * clf.V(xi) + solution.zeta + 1e-6 * (1 + abs(v_dot)))
                    self.assertLess(max(stationarity, complementarity), 1e-6)
                    self.assertLess(primal, 1e-8)
                    self.assertLess(dual, 1e-8)
                    np.testing.assert_allclose(other.x[:-1], solution.x[:-1], atol=1e-5 * (1 + np.abs(solution.x[:-1]).max()))


if __name__ == "__main__":
    unittest.main()
