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
