# The four-agent example of the paper (Section V), reproduced as printed except for the
# erratum of agent 3 (docs/design.md#the-papers-example-errata).
#
# Agent 3 as printed (B3 = [0 1 1]^T, C3 = [0 1 0]) has a transmission zero at the origin:
# det [[A3, B3], [C3, 0]] = 0, so the regulator equations are singular (Assumption 3 fails)
# and the scenario loader rejects it (see tests/data/paper_printed_agent3.yaml). The printed
# K31 = [-2.7331 -2.3372 -3.5835] is exactly the LQR gain (Q = I, R = 1) for B3 = [0 0 1]^T,
# and the printed K32 = 3.3166 equals U3 - K31 X3 for C3 = [1 0 0]; those are used here.
#
# Gains are not given: the default LQR (Q = I, R = 1) reproduces every printed K_i1, K_i2.
# Parameters as printed: alpha 1, beta 10, c0 = c0_comm = 0, c1 = c1_comm = 5, gamma 0.5,
# gamma_comm 0.1, initial values uniform in [-5, 5] (seed 1; the paper gives none).
# The paper states no event-check period; h = 0.01 s is our choice.
# `etoc audit` shows that these parameters break Lemma 1 (alpha, beta) and Theorem 1
# (gamma < min(1, 1/(2 lambda_max P_i), gamma_comm)); the run still converges, slowly
# (max |y_i - y*| about 3e-2 at 30 s, 3e-3 at 60 s).
name: paper_example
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
  alpha: 1
  beta: 10
  c0: 0
  c1: 5
  gamma: 0.5
  c0_comm: 0
  c1_comm: 5
  gamma_comm: 0.1
  h: 0.01
  duration: 30
  modes: {communication: event, control: event}
initial:
  seed: 1
  range: [-5, 5]
