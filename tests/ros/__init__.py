"""Tests that start real rclpy processes over DDS, the way users start them."""
