"""etoc agent package: the ROS 2 nodes (``agent_node``, ``supervisor_node``) with the ROS-free
parts they share (``protocol``, ``contracts``, ``inbox``, ``watch``, ``faults``), the run records
(``records``: bag writer, reader, recovery, tables) and the ``etoc`` command line (``cli``).

Importing the package imports neither rclpy nor any of its modules.
"""
