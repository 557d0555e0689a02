"""etoc agent package: command line and (later) the ROS 2 nodes; importing it needs no rclpy."""
