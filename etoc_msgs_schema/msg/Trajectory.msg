# Agent -> recorder, on /etoc/agent_<i>/trajectory: the per-tick reports of many ticks,
# in tick order. Entry n of every array below is the report of tick tick[n], i.e. the
# agent's state at t_{tick[n]+1}, exactly what one Telemetry tick report used to hold.
uint32 agent_id
# Length of x per tick: x holds the ticks' x vectors one after another.
uint32 n_x
# The agent's own clock (simulated seconds) when it published this batch: in realtime
# the supervisor compares it with its own clock (the skew).
float64 clock_now
int64[] tick
# The agent's own clock when it completed each tick (realtime: its lag).
float64[] clock_seen
uint64[] latest_seq
float64[] x
float64[] y
float64[] z
float64[] v
float64[] u
bool[] comm_fired
bool[] control_fired
float64[] comm_error
float64[] comm_threshold
float64[] control_error
float64[] control_threshold
uint64[] comm_events
uint64[] control_events
float64[] compute_seconds
# An external plant (docs/scenario-format.md#external-plants), per tick; empty for an
# internal one. The age of the sample the tick used (the agent's clock minus the sample's
# header.stamp, seconds), the largest model residual of the samples that came since the
# previous tick (nan: none came), how many came, and how many of them were beyond the
# residual bound. float32, not float64: rclpy's serializer reports 8 bytes of slack after
# an empty float64[] here, and the tags are put in place of the message's last 8 bytes
# (runtime/keys.py: seal), so an internal plant's batch went out untagged.
float32[] sample_age
float32[] residual
uint32[] samples
uint32[] residual_over
# The sender's incarnation: 0 at its first start, one more each time it is restarted
# (launch.sh --respawn). A receiver orders (incarnation, seq), so a restarted agent's
# sequence numbers are accepted without a false gap or a false "invalid".
# The agent's process, for naming an overload (runtime/overload.py): its OS process id
# and the CPU seconds (user + system) it had used when this batch was made.
uint32 process_id
float64 process_cpu_s
uint32 incarnation
# Authentication (docs/security.md): one 16-byte tag per receiver, mac_to[n] being the
# receiver of bytes mac[16 n : 16 n + 16] (0 = the supervisor). Each tag is keyed BLAKE2b
# (16 bytes) under the key of the link sender -> receiver for this run, over the topic and
# every byte of the message before mac_to. Empty in a run without keys.
uint32[] mac_to
uint8[] mac
