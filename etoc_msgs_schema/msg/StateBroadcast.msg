# Generator state (z_i, v_i) of one agent, published on /etoc/agent_<i>/state
# only when its communication trigger fires (and once at t = 0).
uint32 agent_id
# 1 for the broadcast at t = 0, then one more per communication event.
uint64 seq
# Index k of the event-check tick t_k = k h at which the event fired.
uint64 tick
# Simulated time t_k.
builtin_interfaces/Time stamp
float64 z
float64 v
