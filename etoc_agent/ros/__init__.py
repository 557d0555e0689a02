"""The rclpy shell: the two nodes, message conversion, QoS, parameters and the executor.

Each node file holds its node's course; its wiring is apart (``agent_io``, ``recorder``,
``graph_watch``) and so is its process loop (``agent_loop``, ``supervisor_loop``).

The only modules of etoc that import rclpy. They move messages, clocks and bytes; the
decisions are made in :mod:`etoc_agent.runtime`.
"""
