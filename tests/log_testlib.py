"""A logger stand-in for the pure modules that log through an rclpy logger (``info``,
``warning``, ``error``): it records the lines so that a test can check them."""
from __future__ import annotations


class RecordingLog:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []  # (level, text) in order

    def info(self, text: str) -> None:
        self.lines.append(("info", text))

    def warning(self, text: str) -> None:
        self.lines.append(("warning", text))

    def error(self, text: str, **_rclpy_options) -> None:  # e.g. throttle_duration_sec
        self.lines.append(("error", text))

    def texts(self, level: str) -> list[str]:
        return [text for lvl, text in self.lines if lvl == level]
