# Agent i -> its out-neighbours and the recorder, on /etoc/agent_<i>/ack, once per
# lockstep tick: "tick `tick` is done, and my latest broadcast is `seq`". An out-neighbour
# advances over tick+1 once it holds, from each in-neighbour, this acknowledgement and
# the broadcast it names (a decentralised barrier: the supervisor is off the path).
uint32 agent_id
# The tick just completed (the agent is now at t_{tick+1}).
int64 tick
# This agent's latest broadcast sequence number, after this tick's trigger.
uint64 seq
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
