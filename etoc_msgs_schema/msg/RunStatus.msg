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
# Authentication (docs/security.md): one 16-byte tag per receiver, mac_to[n] being the
# receiver of bytes mac[16 n : 16 n + 16] (0 = the supervisor). Each tag is keyed BLAKE2b
# (16 bytes) under the key of the link sender -> receiver for this run, over the topic and
# every byte of the message before mac_to. Empty in a run without keys.
uint32[] mac_to
uint8[] mac
