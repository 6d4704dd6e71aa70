"""Counting the messages a recording subscription missed (no rclpy here).

A keep-last reader that falls behind by more than its depth, or a transport drop that the
writer can no longer repair, loses samples without any DDS event. The publisher's
sequence numbers (``publication_sequence_number`` in rclpy's message info) still show
it: they count up by one per sample of a writer. rclpy's message info does not say
which writer sent a sample, so gaps are counted only while a topic has exactly one
matched publisher; a number that goes back means a new writer (a restarted node) and
starts the count afresh. The first sample of a subscription never counts as a gap:
what was published before the recorder joined is not a loss of the recorder.
"""
from __future__ import annotations


class SequenceGapCounter:
    """Per-topic count of samples skipped by the publisher's sequence numbers."""

    def __init__(self) -> None:
        self._last: dict[str, int] = {}
        self._lost: dict[str, int] = {}

    def observe(self, topic: str, sequence: int | None, single_publisher: bool) -> int:
        """Record one received sample; returns how many samples were skipped before it."""
        if sequence is None or sequence <= 0 or not single_publisher:
            # unknown numbering, or several writers interleaving: cannot tell a gap
            self._last.pop(topic, None)
            return 0
        last = self._last.get(topic)
        self._last[topic] = sequence
        if last is None or sequence <= last:
            return 0
        skipped = sequence - last - 1
        if skipped:
            self._lost[topic] = self._lost.get(topic, 0) + skipped
        return skipped

    def lost(self) -> dict[str, int]:
        """Topics with skipped samples -> how many (topics without losses are absent)."""
        return dict(self._lost)

    def total(self) -> int:
        return sum(self._lost.values())


def close_report(output: str, counts: dict[str, int], lost: dict[str, int]) -> tuple[str, str | None]:
    """The log of a closed recording: messages per topic (and lost ones), and the error
    line when any were lost (None otherwise)."""
    lines = [f"closed {output}: {sum(counts.values())} messages on {len(counts)} topics"]
    lines += [f"  {topic}: {count}" + (f" ({lost[topic]} lost)" if topic in lost else "")
              for topic, count in counts.items()]
    error = f"{sum(lost.values())} messages were lost by the recorder: {lost}" if lost else None
    return "\n".join(lines), error
