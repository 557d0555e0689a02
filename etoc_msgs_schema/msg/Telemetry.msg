# Agent -> supervisor, on /etoc/agent_<i>/telemetry: the reports that are not ticks (the
# per-tick reports travel in Trajectory batches, the lockstep acknowledgements on Ack):
# READY at t = 0; FINAL after the stop tick, with the link counters complete; WAITING, a
# heartbeat while a tick waits for a neighbour's broadcast (see waiting_for).
int64 READY=-1
int64 FINAL=-2
int64 WAITING=-3
uint32 agent_id
# The tick just completed (the agent is now at t_{tick+1}), or READY.
int64 tick
# Simulated time the state below refers to.
builtin_interfaces/Time stamp
# The agent's own ROS clock (use_sim_time) when it made this report: the supervisor
# compares it with its clock to measure each agent's lag and the clock skew.
builtin_interfaces/Time clock_seen
# This agent's latest broadcast sequence number (after this tick's trigger).
uint64 latest_seq
float64[] x
float64 y
float64 z
float64 v
float64 u
bool comm_fired
bool control_fired
# Trigger quantities at this tick: error and threshold.
float64 comm_error
float64 comm_threshold
float64 control_error
float64 control_threshold
uint64 comm_events
uint64 control_events
# Wall-clock time the agent spent on this tick, seconds.
float64 compute_seconds
# Per in-neighbour link (link_from[n] -> this agent): valid broadcasts received, sequence
# numbers skipped, messages dropped as invalid, and messages dropped by an injected fault.
uint32[] link_from
uint64[] link_received
uint64[] link_gaps
uint64[] link_invalid
uint64[] link_injected
# FINAL: per link, the newest sequence number taken in, and the sequence numbers skipped
# (lost on the way) as ranges [first, last] of sender link_missing_from[n], at most 8 a link.
uint64[] link_last_seq
uint32[] link_missing_from
uint64[] link_missing_first
uint64[] link_missing_last
# In-neighbours whose announced broadcast this agent is still waiting for.
uint32[] waiting_for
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
