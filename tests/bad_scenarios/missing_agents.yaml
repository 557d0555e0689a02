# no agents key
# expect: <top level>: expected key 'agents'
name: missing_agents
graph:
  edges: ["1 -> 2", "2 -> 1"]
params:
  alpha: 1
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
