"""Phase variables and virtual-constraint outputs (paper §III) and the derivative terms the
controllers use (§IV), checked against finite differences and the plant's forward kinematics."""

import unittest

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable

from hzd_drake import human_data as hd
from hzd_drake.model import Model
from hzd_drake.outputs import DomainOutputs, OutputError, domain_outputs, hip_velocity_coefficients, output_names
from hzd_drake.phase import (
    DOMAINS,
    STATE_PHASE_DOMAINS,
    AngleMap,
    delta_row,
    phase,
)
from hzd_drake.subject import reference_subject

SUBJECT = reference_subject(1)
FULL = Model(SUBJECT)
SUB = Model(SUBJECT, subsystem=True)
DEGREE = 5
RANGES = {"rhs": (0.0, 0.25), "rts": (0.05, 0.2), "rhl": (0.2, 0.3), "lhs": (0.55, 0.8),
          "lts": (0.4, 0.62), "lhl": (0.62, 0.85)}  # δ⁰, δᶠ (m or rad) or t₀, t₀ + T (s)
V_HIP = 1.1


def alpha_for(domain, seed=0):
    """Random full-view coefficients, smooth enough that finite differences stay accurate."""
    rows = len(output_names(domain)[1])
    return np.random.default_rng(seed).normal(scale=0.4, size=(rows, DEGREE + 1))


def outputs(model, domain, seed=0, **kw):
    v_hip = V_HIP if domain == "rts" else None
    return domain_outputs(model, domain, alpha_for(domain, seed), *RANGES[domain], v_hip=v_hip, **kw)


def random_state(model, seed, out=None):
    """Random (q, q̇, q̈); with ``out``, shifted along the pitch so that τ = 0.4 and |τ̇| ≤ 3,
    as inside a domain (far outside [0, 1] the extrapolated Bézier is huge)."""
    rng = np.random.default_rng(seed)
    n = model.num_positions
    q, v, a = rng.normal(scale=0.3, size=n), rng.normal(scale=0.8, size=n), rng.normal(scale=2.0, size=n)
    if out is not None and out.phase.state_based:
        pitch, row = model.index("qbar_pitch" if model.subsystem else "q_pitch"), out.phase.dtau_dq
        q[pitch] += (0.4 - out.phase.tau(q)) / row[pitch]
        v *= min(1.0, 3.0 / abs(out.phase.tau_dot(v)))
    return q, v, a


def sample_time(domain):
    start, end = RANGES[domain]
    return start + 0.37 * (end - start)


class PhaseTest(unittest.TestCase):
    def setUp(self):
        self.sub = AngleMap.from_model(SUB)

    def delta(self, domain, pitch, knee, ankle):
        """δ of the subsystem at the given angles (scalars or arrays)."""
        row = delta_row(self.sub, domain)
        return sum(row[SUB.index(n)] * np.asarray(x) for n, x in zip(("qbar_pitch", "theta_pk", "theta_pa"), (pitch, knee, ankle)))

    def test_rigid_leg_rolling_over_a_flat_foot_increases_every_state_phase(self):
        # The leg rotates forward (clockwise: our pitch decreases) about a flat foot; a bent knee
        # just tilts the shank. The foot stays flat: pitch − knee + ankle = 0.
        forward = np.linspace(-0.35, 0.35, 41)
        for knee in (0.0, 0.3):
            pitch = knee - forward
            for domain in STATE_PHASE_DOMAINS:
                with self.subTest(knee=knee, domain=domain):
                    delta = np.array([self.delta(domain, p, knee, knee - p) for p in pitch])
                    self.assertTrue(np.all(np.diff(delta) > 0))

    def test_hip_progression_is_the_socket_over_sole_distance_to_first_order(self):
        # Exact horizontal distance from the insole point under the ankle to the socket.
        plant, context = SUB.plant, SUB.context
        foot = plant.GetFrameByName("prosthesis_foot")
        r_pa = self.sub.lengths.r_pa

        def progression(qbar):
            plant.SetPositions(context, qbar)
            sole = plant.CalcPointsPositions(context, foot, [0.0, 0.0, -r_pa], plant.world_frame())
            return qbar[SUB.index("qbar_x")] - sole[0, 0]

        h, n = 1e-6, SUB.num_positions
        gradient = [(progression(h * e) - progression(-h * e)) / (2 * h) for e in np.eye(n)]
        np.testing.assert_allclose(delta_row(self.sub, "rhl"), gradient, atol=1e-8)

    def test_hip_progression_increases_through_prosthesis_stance_on_human_data(self):
        for name in hd.SHIPPED_FILES:
            data = hd.shipped_data(name)
            for domain in STATE_PHASE_DOMAINS:
                start, end = hd.DOMAIN_PERCENT[domain]
                inside = (data.percent >= start) & (data.percent <= end)
                a = data.angles
                # Torso upright: the socket pitch is the thigh's, i.e. the right hip angle.
                delta = self.delta(domain, a["theta_rh"][inside], a["theta_pk"][inside], a["theta_pa"][inside])
                with self.subTest(data=name, domain=domain):
                    self.assertTrue(np.all(np.diff(delta) > 0))

    def test_tau_is_0_at_the_start_and_1_at_the_end(self):
        for domain in DOMAINS:
            start, end = RANGES[domain]
            p = phase(self.sub, domain, start, end)
            with self.subTest(domain=domain):
                if p.state_based:
                    # Move along ∂δ/∂q to reach δ = start and δ = end.
                    row = delta_row(self.sub, domain)
                    for target, expected in ((start, 0.0), (end, 1.0)):
                        q = row * target / (row @ row)
                        self.assertAlmostEqual(p.tau(q), expected, places=12)
                    self.assertEqual(p.tau_dot(np.zeros(SUB.num_positions)), 0.0)
                else:
                    self.assertAlmostEqual(p.tau(np.ones(5), start), 0.0, places=12)
                    self.assertAlmostEqual(p.tau(np.ones(5), end), 1.0, places=12)
                    self.assertAlmostEqual(p.tau_dot(np.ones(5)), 1.0 / (end - start), places=12)

    def test_full_view_socket_pitch_is_torso_pitch_plus_right_hip(self):
        q = FULL.positions(q_pitch=0.1, theta_rh=0.25, theta_pk=0.3, theta_pa=-0.1, theta_lh=0.7)
        qbar = SUB.positions(qbar_pitch=0.35, theta_pk=0.3, theta_pa=-0.1)
        full = AngleMap.from_model(FULL)
        self.assertAlmostEqual(delta_row(full, "rts") @ q, delta_row(self.sub, "rts") @ qbar, places=14)


def trajectory(q0, v0, a, dt):
    """q(t₀ + dt) and q̇(t₀ + dt) along q = q₀ + v₀ t + ½ a t²."""
    return q0 + v0 * dt + 0.5 * a * dt**2, v0 + a * dt


class DerivativeTest(unittest.TestCase):
    VIEWS = (FULL, SUB)

    def cases(self):
        """(model, label, outputs, t): every domain, and rhl on a sub-range of a shared Bézier."""
        for model in self.VIEWS:
            for domain in DOMAINS:
                yield model, domain, outputs(model, domain), sample_time(domain)
            yield model, "rhl on τ ∈ [0.45, 1]", outputs(model, "rhl", tau_range=(0.45, 1.0)), 0.0

    def test_shapes_follow_the_domain_outputs(self):
        for model, domain, out, t in self.cases():
            q, v, _ = random_state(model, 1)
            s = out.evaluate(q, v, t)
            rts = out.domain == "rts"
            n1, n2 = (len(names) for names in output_names(out.domain, model.subsystem))
            self.assertEqual((n1, n2), (int(rts), (1 if rts else 2) + 4 * (not model.subsystem)))
            self.assertEqual(s.J.shape, (n1 + n2, model.num_positions))
            self.assertEqual((s.y.shape, s.Jdot_v.shape), ((n1 + n2,), (n1 + n2,)))

    def test_position_jacobian_matches_central_differences(self):
        h = 1e-6
        for model, domain, out, t in self.cases():
            q, v, _ = random_state(model, 2, out)
            columns = [(out.evaluate(q + h * e, v, t).y2 - out.evaluate(q - h * e, v, t).y2) / (2 * h)
                       for e in np.eye(model.num_positions)]
            with self.subTest(view=model.subsystem, domain=domain):
                np.testing.assert_allclose(out.evaluate(q, v, t).J2, np.array(columns).T, atol=1e-7)

    def test_output_rates_are_derivatives_along_a_trajectory(self):
        h = 1e-5
        for model, domain, out, t in self.cases():
            q0, v0, a = random_state(model, 3, out)
            ahead = out.evaluate(*trajectory(q0, v0, a, h), t + h)
            behind = out.evaluate(*trajectory(q0, v0, a, -h), t - h)
            s = out.evaluate(q0, v0, t)
            with self.subTest(view=model.subsystem, domain=domain):
                np.testing.assert_allclose(s.y2_dot, (ahead.y2 - behind.y2) / (2 * h), atol=1e-7)
                self.assertAlmostEqual(s.tau_dot, (ahead.tau - behind.tau) / (2 * h), places=7)
                # [ẏ₁, ÿ₂] = J q̈ + J̇ q̇, from ẏ along the trajectory.
                rates = np.concatenate([(ahead.y1 - behind.y1), (ahead.y2_dot - behind.y2_dot)]) / (2 * h)
                np.testing.assert_allclose(s.J @ a + s.Jdot_v, rates, atol=1e-6)

    def test_second_derivative_of_y_is_J_qdd_plus_Jdot_qd(self):
        h = 1e-3
        for model, domain, out, t in self.cases():
            q0, v0, a = random_state(model, 4, out)
            y = [out.evaluate(*trajectory(q0, v0, a, k * h), t + k * h).y2 for k in (-2, -1, 0, 1, 2)]
            s = out.evaluate(q0, v0, t)
            with self.subTest(view=model.subsystem, domain=domain):
                expected = (-y[0] + 16 * y[1] - 30 * y[2] + 16 * y[3] - y[4]) / (12 * h**2)  # O(h⁴)
                np.testing.assert_allclose(s.J2 @ a + s.drift2, expected, rtol=1e-7, atol=1e-6)
                # Not trivially satisfied: the phase's curvature term matters.
                self.assertGreater(np.max(np.abs(s.drift2)), 1e-3)

    def test_straight_line_bezier_has_no_curvature_term(self):
        line = np.array([[0.1, 0.5], [-0.2, 0.3]])  # degree 1, prosthesis rows
        out = domain_outputs(SUB, "rhl", line, *RANGES["rhl"])
        q, v, _ = random_state(SUB, 9, out)
        s = out.evaluate(q, v)
        np.testing.assert_array_equal(s.drift2, 0.0)
        np.testing.assert_allclose(s.y2, out.angles.rows(["theta_pk", "theta_pa"]) @ q - line @ [0.6, 0.4], atol=1e-14)

    def test_time_based_phase_has_an_explicit_time_derivative_only(self):
        for model in self.VIEWS:
            out = outputs(model, "lts")
            q, v, _ = random_state(model, 5)
            s, still = out.evaluate(q, v, 0.5), out.evaluate(q, np.zeros_like(v), 0.5)
            np.testing.assert_array_equal(s.J2, out.angles.rows(output_names("lts", model.subsystem)[1]))
            self.assertAlmostEqual(s.tau_dot, 1.0 / (RANGES["lts"][1] - RANGES["lts"][0]))
            np.testing.assert_allclose(s.y2_dot, s.J2 @ v + still.y2_dot, atol=1e-12)
            self.assertGreater(np.max(np.abs(still.y2_dot)), 1e-2)

    def test_hip_velocity_is_positive_when_rolling_forward_over_a_flat_foot(self):
        out = outputs(SUB, "rts")
        # Knee extending, ankle dorsiflexing with the foot flat: the socket moves forward.
        v = SUB.positions(qbar_pitch=-0.5, theta_pk=-0.2, theta_pa=0.3)
        lengths = out.angles.lengths
        s = out.evaluate(np.zeros(5), v)
        self.assertAlmostEqual(s.y1[0] + V_HIP, hip_velocity_coefficients(lengths) @ [-0.5, -0.2, 0.3])
        self.assertGreater(s.y1[0] + V_HIP, 0.0)

    def test_hip_velocity_is_the_rate_of_the_rts_phase_variable(self):
        # v_rhip = δ̇_rts: holding it at v^d advances τ at the steady rate v^d / (δᶠ − δ⁰).
        out = outputs(SUB, "rts")
        q, v = np.random.default_rng(3).normal(scale=0.3, size=(2, 5))
        start, end = RANGES["rts"]
        s = out.evaluate(q, v)
        self.assertAlmostEqual(s.y1[0] + V_HIP, s.tau_dot * (end - start), places=12)


def socket_state(q, v, a):
    """(q̄, q̄̇, q̄̈) of the subsystem from the full model's state: the socket frame's position
    by forward kinematics, its pitch q_pitch + θ_rh, the prosthesis joints copied."""
    plant, context = FULL.plant, FULL.set_state(q, v)
    socket, world = plant.GetFrameByName("prosthesis_socket"), plant.world_frame()
    position = socket.CalcPoseInWorld(context).translation()[[0, 2]]
    jacobian = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, socket, np.zeros(3), world, world)[[0, 2]]
    bias = plant.CalcBiasTranslationalAcceleration(context, JacobianWrtVariable.kV, socket, np.zeros(3), world, world)[[0, 2], 0]

    def subsystem(xz, x):
        return SUB.positions(qbar_x=xz[0], qbar_z=xz[1], qbar_pitch=x[FULL.index("q_pitch")] + x[FULL.index("theta_rh")],
                             theta_pk=x[FULL.index("theta_pk")], theta_pa=x[FULL.index("theta_pa")])

    return subsystem(position, q), subsystem(jacobian @ v, v), subsystem(jacobian @ a + bias, a)


class ViewAgreementTest(unittest.TestCase):
    def test_subsystem_outputs_equal_the_full_models_prosthesis_outputs(self):
        for domain in DOMAINS:
            full, sub = outputs(FULL, domain), outputs(SUB, domain)
            q, v, a = random_state(FULL, 6, full)
            qbar, vbar, abar = socket_state(q, v, a)
            t = sample_time(domain)
            f, s = full.evaluate(q, v, t), sub.evaluate(qbar, vbar, t)
            keep = slice(4, None)  # the prosthesis rows follow the four human joints
            with self.subTest(domain=domain):
                self.assertAlmostEqual(f.tau, s.tau, places=12)
                self.assertAlmostEqual(f.tau_dot, s.tau_dot, places=12)
                np.testing.assert_allclose(f.y1, s.y1, atol=1e-12)
                np.testing.assert_allclose(f.y2[keep], s.y2, atol=1e-12)
                np.testing.assert_allclose(f.y2_dot[keep], s.y2_dot, atol=1e-12)
                np.testing.assert_allclose((f.J @ a + f.Jdot_v)[int(domain == "rts"):][keep],
                                           (s.J2 @ abar + s.drift2), atol=1e-10)
                np.testing.assert_allclose(f.J1 @ a, s.J1 @ abar, atol=1e-12)

    def test_subsystem_state_from_the_full_state_places_the_prosthesis_alike(self):
        q, _, _ = random_state(FULL, 7)
        qbar = socket_state(q, q, q)[0]
        for name in ("prosthesis_socket", "prosthesis_foot"):
            full = FULL.plant.GetFrameByName(name).CalcPoseInWorld(FULL.set_state(q))
            sub = SUB.plant.GetFrameByName(name).CalcPoseInWorld(SUB.set_state(qbar))
            with self.subTest(frame=name):
                self.assertTrue(full.IsNearlyEqualTo(sub, 1e-12))


class ZeroOutputTest(unittest.TestCase):
    def state_on_constraint(self, model, domain, tau, tau_dot):
        """(q, v, t) with y = 0, ẏ₂ = 0, τ = tau and (state-based) τ̇ = tau_dot."""
        out = outputs(model, domain)
        q = np.random.default_rng(8).normal(scale=0.2, size=model.num_positions)
        names = output_names(domain, model.subsystem)[1]
        q[[model.index(n) for n in names]] = out.desired(tau)
        start, end = RANGES[domain]
        p = out.phase
        if p.state_based:
            t = 0.0
            pitch = model.index("qbar_pitch" if model.subsystem else "q_pitch")  # in δ, in no output
            q[pitch] += (tau - p.tau(q)) / p.dtau_dq[pitch]
        else:
            t = start + tau * (end - start)
        s = out.evaluate(q, np.zeros_like(q), t)
        rows, rhs = [s.J2], [-s.y2_dot]  # ẏ₂ = J₂ v + ẏ₂(v = 0)
        if s.J1.size:  # v_rhip = δ̇ fixes τ̇ in rts
            rows, rhs = rows + [s.J1], rhs + [[V_HIP]]
        elif p.state_based:
            rows, rhs = rows + [p.dtau_dq[None, :]], rhs + [[tau_dot]]
        v = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
        return out, q, v, t

    def test_outputs_vanish_on_the_desired_trajectory(self):
        for model in (FULL, SUB):
            for domain in DOMAINS:
                out, q, v, t = self.state_on_constraint(model, domain, 0.6, 2.5)
                s = out.evaluate(q, v, t)
                with self.subTest(view=model.subsystem, domain=domain):
                    self.assertAlmostEqual(s.tau, 0.6, places=12)
                    np.testing.assert_allclose(s.y, 0.0, atol=1e-12)
                    np.testing.assert_allclose(s.y2_dot, 0.0, atol=1e-10)
                    if domain == "rts":  # v_rhip is δ̇: it sets τ̇
                        start, end = RANGES[domain]
                        self.assertAlmostEqual(s.tau_dot, V_HIP / (end - start), places=10)
                    elif out.phase.state_based:
                        self.assertAlmostEqual(s.tau_dot, 2.5, places=10)
                    # A knee slightly off is an output error, through θ_pk and (in δ) through τ.
                    q[model.index("theta_pk")] += 1e-5
                    y2 = out.evaluate(q, v, t).y2
                    np.testing.assert_allclose(y2, 1e-5 * s.J2[:, model.index("theta_pk")], atol=1e-7)
                    self.assertGreater(np.max(np.abs(y2)), 5e-6)

    def test_shared_bezier_sub_range_continues_across_ts_and_hl(self):
        fits = hd.fit_domains(hd.subject_data(1))
        alpha = fits["rts_rhl"].alpha
        joints = list(hd.JOINTS)
        rhl_alpha = alpha
        rts_alpha = alpha[[joints.index(n) for n in output_names("rts")[1]]]
        _, rts_range = hd.domain_segment("rts")
        _, rhl_range = hd.domain_segment("rhl")
        angles = AngleMap.from_model(FULL)
        rts = DomainOutputs(angles, phase(angles, "rts", 0.0, 1.0), rts_alpha, v_hip=V_HIP, tau_range=rts_range)
        rhl = DomainOutputs(angles, phase(angles, "rhl", 0.0, 1.0), rhl_alpha, tau_range=rhl_range)
        np.testing.assert_allclose(rts.desired(1.0), rhl.desired(0.0)[:-1], atol=1e-12)
        np.testing.assert_allclose(rhl.desired(0.0), fits["rts_rhl"].at_percent(31.0), atol=1e-12)
        np.testing.assert_allclose(rhl.desired(1.0), fits["rts_rhl"].at_percent(50.0), atol=1e-12)


class BadInputTest(unittest.TestCase):
    def assertRaisesMessage(self, text, function, *args, **kw):
        with self.assertRaises(OutputError) as caught:
            function(*args, **kw)
        self.assertIn(text, str(caught.exception))

    def test_unknown_domain(self):
        self.assertRaisesMessage("unknown domain 'ltl'", domain_outputs, FULL, "ltl", alpha_for("rhs"), 0.0, 1.0)
        self.assertRaisesMessage("unknown domain", output_names, "walk")

    def test_alpha_shape(self):
        alpha = alpha_for("rhs")
        self.assertRaisesMessage("got (5, 6)", domain_outputs, FULL, "rhs", alpha[:5], 0.0, 1.0)
        self.assertRaisesMessage("got (6,)", domain_outputs, FULL, "rhs", alpha[0], 0.0, 1.0)
        self.assertRaisesMessage("rows ['theta_pk', 'theta_pa']", domain_outputs, SUB, "rhs", alpha[:3], 0.0, 1.0)
        alpha[2, 3] = np.nan
        self.assertRaisesMessage("NaN", domain_outputs, FULL, "rhs", alpha, 0.0, 1.0)

    def test_subsystem_view_accepts_full_or_own_alpha(self):
        alpha = alpha_for("rhl")
        own, full = (domain_outputs(SUB, "rhl", a, 0.0, 1.0) for a in (alpha[4:], alpha))
        np.testing.assert_array_equal(own.desired(0.3), full.desired(0.3))

    def test_hip_velocity_only_and_always_in_rts(self):
        self.assertRaisesMessage("needs a finite desired hip velocity", domain_outputs, SUB, "rts", alpha_for("rts"), 0.0, 1.0)
        self.assertRaisesMessage("no velocity output", domain_outputs, SUB, "rhl", alpha_for("rhl"), 0.0, 1.0, v_hip=1.0)

    def test_phase_ranges(self):
        self.assertRaisesMessage("δ⁰ < δᶠ", domain_outputs, SUB, "rhl", alpha_for("rhl"), 0.3, 0.1)
        self.assertRaisesMessage("t0 < t0 + T", domain_outputs, SUB, "lts", alpha_for("lts"), 1.0, 1.0)
        self.assertRaisesMessage("finite", domain_outputs, SUB, "lhl", alpha_for("lhl"), 0.0, np.inf)

    def test_tau_range(self):
        self.assertRaisesMessage("tau_range", outputs, SUB, "rhl", tau_range=(0.5, 0.2))

    def test_state_shape(self):
        out = outputs(SUB, "rhs")
        self.assertRaisesMessage("shape (5,)", out.evaluate, np.zeros(11), np.zeros(11))

    def test_subsystem_has_no_human_angles(self):
        self.assertRaisesMessage("no angle(s) ['theta_lh']", AngleMap.from_model(SUB).rows, ["theta_lh"])


if __name__ == "__main__":
    unittest.main()
