# Supervisor -> agents (clock protocol), on /etoc/tick.
# Lockstep: tick 0, sent once every agent is ready, starts the run; the agents then pace
# each other by their acknowledgements (Ack.msg).
# Realtime: one message with tick 0 announces the start (start_unix below); agents then
# keep time on their own clocks at period h. The stop message ends either mode.
uint64 tick
# t_k.
builtin_interfaces/Time stamp
# For every agent j (agent_ids[n]), the sequence number of j's latest broadcast made
# at or before t_k: a receiver integrates with exactly that broadcast of each neighbour.
uint32[] agent_ids
uint64[] latest_seq
# True on the last message of a run: agents finish and exit.
bool stop
# Realtime: the wall-clock (Unix) time in seconds at which simulated time is 0, and the
# real-time factor (simulated seconds per wall second). 0 in lockstep.
float64 start_unix
float64 real_time_factor
# Authentication (docs/security.md): one 16-byte tag per receiver, mac_to[n] being the
# receiver of bytes mac[16 n : 16 n + 16] (0 = the supervisor). Each tag is keyed BLAKE2b
# (16 bytes) under the key of the link sender -> receiver for this run, over the topic and
# every byte of the message before mac_to. Empty in a run without keys.
uint32[] mac_to
uint8[] mac
