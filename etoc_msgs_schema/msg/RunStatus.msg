# Supervisor -> everyone, on /etoc/status: run phase changes and faults.
uint8 STARTING=0
uint8 RUNNING=1
uint8 FINISHED=2
uint8 FAULT=3
uint8 phase
builtin_interfaces/Time stamp
# Clock mode: "lockstep" or "realtime".
string clock_mode
# Human-readable detail, e.g. the agent that stopped answering.
string detail
