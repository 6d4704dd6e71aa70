"""Shared, rclpy-free building blocks of the UAV search-and-rescue stack."""
