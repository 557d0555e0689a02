# New held input u_i, published on /etoc/agent_<i>/control only on a control event.
uint32 agent_id
# 1 for the first control at t = 0, then one more per control event.
uint64 seq
# Index k of the tick t_k at which the sample was taken.
uint64 tick
builtin_interfaces/Time stamp
# u = K1 x + K2 z, computed from the sample below.
float64 u
float64[] x
float64 z
