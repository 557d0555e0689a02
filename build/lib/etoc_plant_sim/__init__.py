"""ROS-free controller core of etoc: plants, gains, costs, graph, step, twin, audit."""
