"""The ROS-free runtime: the agent's protocol, the supervisor's judgement, the inbox.

Nothing here imports rclpy; the nodes in :mod:`etoc_agent.ros` feed these state machines
messages and clock readings and carry out what they return.
"""
