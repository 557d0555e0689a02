"""The ROS-free runtime: the agent's protocol, the supervisor's judgement, the inbox,
and the supervisor's start-up from its parameters and its progress file.

Nothing here imports rclpy; the nodes in :mod:`etoc_agent.ros` feed these state machines
messages and clock readings and carry out what they return.
"""
