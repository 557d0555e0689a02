# Tuned by etoc tune (etoc_plant_sim/tune.py):
#   etoc tune scenarios/paper_example.yaml --tol 1e-3 --horizon 30 --seeds 5 --budget 480 --out scenarios/paper_example_tuned.yaml --plot docs/tune
# Agents, costs, graph and initial values: those of scenarios/paper_example.yaml (its comments say why).
# Objective: the median over 5 initial conditions (the scenario's own, then seeds 10001..10004 drawn
#   from initial.range) of the broadcasts, summed over agents, up to the tick from
#   which max_i |y_i - y*| <= 0.001 holds until t = 30 s;
#   plus 0.1 x the control updates counted the same way; plus 2 s x the same
#   sum per second after settling, run to max(T, 5 x t_settle), which
#   must stay within the tolerance. A parameter set with a run that has not settled
#   is infeasible.
#   c0 = c0_comm = max(own, 0.1 x tol): Corollary 1 b, an error band.
# Search: local from the source's params + global Halton, seed 0, 480 fast evaluations, free alpha,beta,c1,gamma,c1_comm,gamma_comm;
#   the reference twin agreed with the fast evaluator on the winner. Figures below are the reference twin's.
# Before (the source's params): does not settle in 5 of 5 initial conditions (worst final error 0.0757)
# After (these params, as written): 77 broadcasts, 143 control updates, settled at 20.4 s; steady state 1.39 broadcasts and 3.87 control updates per s up to 106.05 s
# On 5 initial conditions the tuning never saw (seeds 20001..20005): 85 broadcasts, 144 control updates, settled at 21.42 s, within tol until 102 s
name: paper_example_tuned
agents:
- id: 1
  A:
  - [1]
  B: [1]
  C: [1]
  cost: (s - 2)**2 / 2
- id: 2
  A:
  - [0, 1]
  - [-1, 0]
  B: [0, 1]
  C: [1, 0]
  cost: s**2 * log(1 + s**2) + (s + 1)**2
- id: 3
  A:
  - [0, 1, 0]
  - [-1, 0, 1]
  - [2, 0, 1]
  B: [0, 0, 1]
  C: [1, 0, 0]
  cost: log(exp(-0.1 * s) + exp(0.3 * s)) + s**2
- id: 4
  A:
  - [0, 1]
  - [0, 0]
  B: [0, 1]
  C: [1, 0]
  cost: s**2 / (25 * sqrt(s**2 + 1)) + (s - 3)**2
graph:
  edges: [1 -> 2, 3 -> 1, 2 -> 3, 3 -> 4, 4 -> 3]
params:
  alpha: 0.522
  beta: 2.26
  c0: 0.0001
  c1: 1.23
  gamma: 0.295
  c0_comm: 0.0001
  c1_comm: 2.35
  gamma_comm: 0.391
  h: 0.01
  duration: 30
  modes: {communication: event, control: event}
initial:
  seed: 1
  range: [-5, 5]
