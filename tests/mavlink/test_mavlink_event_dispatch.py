"""The session's event thread on its own (mavlink_bridge.event_dispatch)."""
from mavlink_bridge.event_dispatch import EventDispatcher


def test_events_arrive_in_order_and_a_failing_callback_neither_stops_nor_hides_them(capfd):
    got = []

    def callback(level, text):
        if text == "boom":
            raise ValueError("callback bug")
        got.append((level, text))

    d = EventDispatcher(callback)
    d.emit("info", "one")
    d.emit("warn", "boom")
    d.emit("error", "two")
    d.thread.start()
    d.stop()
    d.thread.join(30.0)
    assert not d.thread.is_alive()
    assert got == [("info", "one"), ("error", "two")]
    err = capfd.readouterr().err
    assert "event callback failed on (warn) 'boom'" in err and "callback bug" in err


def test_without_a_callback_nothing_is_queued():
    d = EventDispatcher(None)
    d.emit("info", "dropped")
    d.stop()
    d.thread.start()
    d.thread.join(30.0)
    assert not d.thread.is_alive()
