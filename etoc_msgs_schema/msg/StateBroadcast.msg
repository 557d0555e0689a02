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
# The sender's incarnation: 0 at its first start, one more each time it is restarted
# (launch.sh --respawn). A receiver orders (incarnation, seq), so a restarted agent's
# sequence numbers are accepted without a false gap or a false "invalid".
uint32 incarnation
# Authentication (docs/security.md): one 16-byte tag per receiver, mac_to[n] being the
# receiver of bytes mac[16 n : 16 n + 16] (0 = the supervisor). Each tag is keyed BLAKE2b
# (16 bytes) under the key of the link sender -> receiver for this run, over the topic and
# every byte of the message before mac_to. Empty in a run without keys.
uint32[] mac_to
uint8[] mac
