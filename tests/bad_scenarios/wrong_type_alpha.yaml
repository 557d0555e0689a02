# params.alpha is a string
# expect: params\.alpha: expected a finite number
name: wrong_type_alpha
agents:
  - id: 1
    A: [[-1]]
    B: [1]
    C: [1]
    cost: "(s - 1)**2"
  - id: 2
    A: [[0, 1], [0, 0]]
    B: [0, 1]
    C: [1, 0]
    cost: "(s - 2)**2"
graph:
  edges: ["1 -> 2", "2 -> 1"]
params:
  alpha: "fast"
  beta: 2
  c0: 0
  c1: 1
  gamma: 0.1
  c0_comm: 0
  c1_comm: 1
  gamma_comm: 0.1
  h: 0.01
  duration: 1.0
  modes: {communication: event, control: event}
initial:
  seed: 0
  range: [-5, 5]
