# Agent -> supervisor, on /etoc/ack, once per lockstep tick: "tick `tick` is done".
uint32 agent_id
# The tick just completed (the agent is now at t_{tick+1}).
int64 tick
# This agent's latest broadcast sequence number, after this tick's trigger.
uint64 seq
