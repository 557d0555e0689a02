# Recorder only, on /etoc/rejected: a message on an etoc topic that failed its check
# (authentication, run id), kept apart so that the genuine channels hold only messages
# that passed. Never published on DDS.
# The supervisor's wall clock (Unix time) when it received the message.
builtin_interfaces/Time stamp
# The topic it came on, and that topic's message type.
string topic
string type_name
# Why it was rejected.
string reason
# The publishers on the topic at the time, from the ROS graph ("node_name gid=..."; a node
# name is chosen by its owner, so it is a lead, not proof), separated by "; ".
string publishers
# The message as received (CDR bytes).
uint8[] data
