# Three first-order agents with quadratic costs on a directed ring: converges within a
# few simulated seconds, for the realtime-mode and fault tests. y* = (1 + 2 + 6) / 3 = 3.
name: fast_consensus
agents:
  - {id: 1, A: [[-1]], B: [1], C: [1], cost: "(s - 1)**2"}
  - {id: 2, A: [[0]], B: [1], C: [1], cost: "(s - 2)**2"}
  - {id: 3, A: [[1]], B: [1], C: [1], cost: "(s - 6)**2"}
graph:
  edges: ["1 -> 2", "2 -> 3", "3 -> 1"]
params:
  alpha: 2
  beta: 4
  c0: 0
  c1: 0.5
  gamma: 0.3
  c0_comm: 0
  c1_comm: 0.5
  gamma_comm: 0.4
  h: 0.01
  duration: 8
  modes: {communication: event, control: event}
initial:
  seed: 7
  range: [-2, 2]
