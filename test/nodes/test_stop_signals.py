"""stop_signals: SIGINT and SIGTERM set an event instead of raising, and are put back."""

import os
import signal
import threading

from dhc_ros.nodes.stop_signals import catch_stop_signals, restore_signals


def test_a_caught_signal_sets_the_event_and_the_old_handlers_come_back():
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    stop = threading.Event()
    old = catch_stop_signals(stop)
    try:
        assert set(old) == {signal.SIGINT, signal.SIGTERM}
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.wait(5.0)
    finally:
        restore_signals(old)
    assert {sig: signal.getsignal(sig) for sig in before} == before


def test_off_the_main_thread_nothing_is_replaced():
    result = {}
    thread = threading.Thread(target=lambda: result.update(old=catch_stop_signals(threading.Event())))
    thread.start()
    thread.join()
    assert result['old'] == {}
