"""The recorder's count of missed samples from publisher sequence numbers (pure logic)."""
from mission_recorder.losses import SequenceGapCounter


def test_gaps_of_one_publisher_are_counted() -> None:
    gaps = SequenceGapCounter()
    assert [gaps.observe("/a", s, True) for s in (5, 6, 7, 10, 11, 20)] == [0, 0, 0, 2, 0, 8]
    assert gaps.lost() == {"/a": 10} and gaps.total() == 10


def test_late_join_restart_and_topics_are_separate() -> None:
    gaps = SequenceGapCounter()
    assert gaps.observe("/a", 100, True) == 0  # joined late: not a loss of the recorder
    assert gaps.observe("/b", 1, True) == 0
    assert gaps.observe("/a", 1, True) == 0  # the publisher restarted
    assert gaps.observe("/a", 3, True) == 1
    assert gaps.observe("/b", 2, True) == 0
    assert gaps.lost() == {"/a": 1}


def test_several_publishers_or_no_numbers_are_not_guessed() -> None:
    gaps = SequenceGapCounter()
    assert gaps.observe("/a", 1, True) == 0
    assert gaps.observe("/a", 50, False) == 0  # a second writer interleaves
    assert gaps.observe("/a", 52, True) == 0  # numbering starts afresh after it
    assert gaps.observe("/a", 53, True) == 0
    assert gaps.observe("/a", None, True) == 0
    assert gaps.observe("/a", 0, True) == 0
    assert gaps.total() == 0
