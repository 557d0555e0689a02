# Agent i -> its out-neighbours and the recorder, on /etoc/agent_<i>/ack, once per
# lockstep tick: "tick `tick` is done, and my latest broadcast is `seq`". An out-neighbour
# advances over tick+1 once it holds, from each in-neighbour, this acknowledgement and
# the broadcast it names (a decentralised barrier: the supervisor is off the path).
uint32 agent_id
# The tick just completed (the agent is now at t_{tick+1}).
int64 tick
# This agent's latest broadcast sequence number, after this tick's trigger.
uint64 seq
