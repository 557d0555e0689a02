"""The user's tools: the ``etoc`` command, its report, tune I/O and the launch plan.

Nothing inside etoc imports this package; it sits on top of the runtime, the ROS layer
and the records.
"""
