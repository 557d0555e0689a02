# agent 3 as printed in the paper: singular regulator equations
# expect: agent 3: regulator equations 0 = A X \+ B U, 1 = C X are singular
# Agent 3 exactly as printed in the paper: singular regulator equations, must be rejected.
name: paper_printed_agent3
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
    B: [0, 1, 1]
    C: [0, 1, 0]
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
