# Supervisor -> agents (lockstep clock protocol), on /etoc/tick.
# Tick k means: advance from t_k to t_{k+1}.
uint64 tick
# t_k.
builtin_interfaces/Time stamp
# For every agent j (agent_ids[n]), the sequence number of j's latest broadcast made
# at or before t_k: a receiver integrates with exactly that broadcast of each neighbour.
uint32[] agent_ids
uint64[] latest_seq
# True on the last message of a run: agents finish and exit.
bool stop
