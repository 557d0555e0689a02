# Supervisor -> agents, on /etoc/plan (transient local, published once): the scenario
# resolved into numbers (etoc_plant_sim/plan.py), so an agent needs only its id.
# Format name, e.g. "etoc-plan/1".
string format
# The plan as JSON.
string plan
# The run this plan is for (a fresh random id per run): every link key of the run is
# derived with it, so no message of another run passes a check in this one.
string run_id
# Authentication (docs/security.md): one 16-byte tag per receiver, mac_to[n] being the
# receiver of bytes mac[16 n : 16 n + 16] (0 = the supervisor). Each tag is keyed BLAKE2b
# (16 bytes) under the key of the link sender -> receiver for this run, over the topic and
# every byte of the message before mac_to. Empty in a run without keys.
uint32[] mac_to
uint8[] mac
