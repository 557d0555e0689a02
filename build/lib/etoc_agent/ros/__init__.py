"""The rclpy shell: the two nodes, message conversion, QoS, parameters and the executor.

The only modules of etoc that import rclpy. They move messages, clocks and bytes; the
decisions are made in :mod:`etoc_agent.runtime`.
"""
