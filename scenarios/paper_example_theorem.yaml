# The paper's example (agent-3 erratum as in paper_example.yaml) with parameters chosen so
# that every condition of Lemma 1 / Theorem 1 that can be met in a simulation holds.
#
# Assumption 1 is audited on params.audit_interval = [-0.5, 2] (initial values are drawn in
# [0, 1.5], y* = 0.6921; in the run below z stays in [-0.02, 1.74]). f2'' is unbounded
# (f2'' ~ 2 ln(1 + s^2)), so A1 holds for f2 only on that interval: h_lower = 1 (f1),
# h_upper = 10.66 (f2 at s = 2). Graph: lambda_2 = 0.7192, lambda_N = 2.7808 of Sym(L).
#
# Holds: alpha = 1000 >= max(1, 2 eta / min(h_lower, lambda_2), 6 h_upper^2/(h_lower lambda_2))
#        = 947.8 (eta = 0.5);
#        0 < gamma_comm = 0.1 < min(1, eta/2) = 0.25; c0_comm = 0, c1_comm = 0.2 > 0;
#        0 < gamma = 0.08 < min(1, 1/(2 max lambda_max(P_i)), gamma_comm) = 0.0909
#        (lambda_max(P_3) = 5.5015); c0 = 0 >= c0_comm; c0 + c1 = 0.2 > 0.
# Fails, on purpose: beta >= 7 alpha^2 lambda_N^2 / lambda_2^2 = 1.05e8. With the held
#        broadcasts the generator is a sampled system whose coupling gain is beta * lambda_N,
#        so beta = 1e8 would need h around 1e-9 s and ~1e10 ticks for the 60 s the plants need
#        (gamma < 0.091 makes the control threshold decay slowly). beta = 100 with
#        h = 1 ms is stable and converges: max |y_i - y*| ~ 3e-4 at 60 s.
#        (Lemma 1 is a sufficient condition; the run shows it is far from necessary.)
# Stiffness: alpha f'' h reaches ~10 per tick, so the z ODE takes several adaptive
# Dormand-Prince substeps per tick (tolerance Z_RTOL = Z_ATOL = 1e-10); beta lambda_N h =
# 0.28 keeps the held-coupling update well inside its stability region.
name: paper_example_theorem
agents:
  - id: 1
    A: [[1]]
    B: [1]
    C: [1]
    cost: "(s - 2)**2 / 2"
  - id: 2
    A: [[0, 1], [-1, 0]]
    B: [0, 1]
    C: [1, 0]
    cost: "s**2 * log(1 + s**2) + (s + 1)**2"
  - id: 3
    A: [[0, 1, 0], [-1, 0, 1], [2, 0, 1]]
    B: [0, 0, 1]   # erratum: printed [0, 1, 1]
    C: [1, 0, 0]   # erratum: printed [0, 1, 0]
    cost: "log(exp(-0.1 * s) + exp(0.3 * s)) + s**2"
  - id: 4
    A: [[0, 1], [0, 0]]
    B: [0, 1]
    C: [1, 0]
    cost: "s**2 / (25 * sqrt(s**2 + 1)) + (s - 3)**2"
graph:
  edges: ["1 -> 2", "3 -> 1", "2 -> 3", "3 -> 4", "4 -> 3"]   # unit weights; i receives j
params:
  alpha: 1000
  beta: 100
  eta: 0.5
  c0: 0
  c1: 0.2
  gamma: 0.08
  c0_comm: 0
  c1_comm: 0.2
  gamma_comm: 0.1
  h: 0.001
  duration: 60
  modes: {communication: event, control: event}
  audit_interval: [-0.5, 2.0]
initial:
  seed: 1
  range: [0.0, 1.5]
