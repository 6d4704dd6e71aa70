"""rclpy-side helpers shared by the nodes (the only part of sar_common that imports rclpy)."""
