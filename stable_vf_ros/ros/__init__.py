"""The only layer that imports rclpy: trainer and generator nodes, parameters, live replay.

Modules here are imported by the console scripts; nothing below this layer imports them.
"""

__all__: list[str] = []
