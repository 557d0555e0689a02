"""Helpers the tests share: launching runs, ROS environments, network namespaces."""
