# hzd_drake/config/controller.yaml with a stiff ν_pd: k_p 1500, k_d 100 (shipped: 100, 20).
# The QP's output feedback reaches a joint through the drive's reflected inertia, as a stiffness
# of about N²J·k_p ≈ 300 N·m/rad, the ideal device's (docs/findings.md §5–6). With
# examples/unaveraged_insole.yaml it tracks at the paper's hardware figures on the wearer's clock:
#   hzd-drake experiment --wearer-clock --support 100,100 \
#     --controller-config examples/stiff_controller.yaml --station-config examples/unaveraged_insole.yaml
# Prosthesis controller gains and weights (paper §IV), ONE file for every subject (§V: "The
# weights and regularization terms in the ID-CLF-QP and the gains in ν_pd were kept consistent
# for all tests"). Loaded by hzd_drake.controllers.config.load_config; every key is required.
# Gains are magnitudes: ν_pd = −(k_p y₂ + k_d ẏ₂ + k_ya ẏ₂ᵃ + k_v y₁) (the paper's signed K = −k).

rate_hz: 111.0                 # §V: the BeagleBone loop

# RES-CLF (§IV, "Subsystem RES-CLF"); Q = clf_q·I, rate γ/ε with γ = λmin(Q)/λmax(P).
clf_epsilon: 0.1
clf_q: 1.0

# ν_pd of §IV.
k_p: 1500.0
k_d: 100.0
k_ya: 1.0
k_v: 10.0

# ID-CLF-QP cost: ‖J̇_c q̇ + J_c q̈ − μ‖² + σ W(Υ) + ρ ζ, W(Υ) = Σ w_i Υ_i² (Tikhonov, per block).
sigma: 1.0e-6
w_qdd: 1.0
w_u: 1.0e-2
w_lambda: 1.0e-4
w_zeta: 1.0
rho: 100.0
holonomic_weight: 1.0          # rows of J̄_h in J_c (soft holonomic constraints)

solver: osqp                   # osqp | clarabel (see controllers/id_clf_qp.py)

# PD baseline and the safe fallback: u = −Aᵀ (k_v y₁ ; k_p y₂ + k_d ẏ₂), saturated.
pd_kp: 150.0
pd_kd: 8.0
pd_kv: 20.0
# "impedance" mode (not the paper's; docs/findings.md §6, session 18): the gait's torque at the
# phase plus this PD on the same outputs. Chosen from eleven gain pairs on the thigh phase: with
# 600/40 subjects 1 and 2 complete 16 and 11 of 20 steps without a handrail; 650/45 and 700/45
# each fell one subject after 6. Stiffer than the baseline's, as the gaits' loaded stance knee needs.
impedance_kp: 600.0
impedance_kd: 40.0
impedance_kv: 20.0
damping: 2.0                   # N·m·s/rad, last-resort fallback u = −damping θ̇

# Sensor plausibility ranges (beyond them an input is a fault).
max_abs_angle: 3.2             # rad
max_abs_rate: 40.0             # rad/s
max_abs_velocity: 10.0         # m/s
max_abs_force: 5000.0          # N
max_abs_moment: 500.0          # N·m

# Stuck-encoder watchdog: an encoder count that has not changed for stuck_encoder_ticks ticks
# while the thigh turns faster than stuck_thigh_rate is stale (damping fallback until it changes).
# One count is 1.6e-5 rad: a walking knee or ankle never holds a count for 45 ms. 0 ticks: off.
stuck_encoder_ticks: 5
stuck_thigh_rate: 0.5          # rad/s (quiet standing sways well below it)
