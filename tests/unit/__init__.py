"""Tests of the ROS-free code: the core, the runtime, the records and the commands."""
