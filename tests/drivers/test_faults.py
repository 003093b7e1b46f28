"""The one FaultReporter both stimulator drivers use (drivers/fault_reporter.py).

The two disciplines it replaces: the RehaStim2's `holding(lock)` (faults found under the link's
read or write lock reach on_fault after the outermost release) and the P24's deferral while its
read lock is held (then notify). Both, plus the send lock, must hold for either driver: the
listener never runs while this thread holds a lock it may need (it may call stop()), and no fault
found under a lock is lost, also when the body raises.
"""

from __future__ import annotations

import itertools
import threading

import pytest

from drivers.base import ChannelStimulation, ManualClock
from drivers.errors import StimulationErrorFault, StimulatorFault, StimulatorLinkLost
from drivers.fault_reporter import FaultReporter
from drivers.mock.emulator_base import Latency
from drivers.mock.p24 import create_emulator as create_p24
from drivers.mock.p24 import remove_emulator as remove_p24
from drivers.mock.rehastim2 import create_emulator as create_rs2
from drivers.mock.rehastim2 import remove_emulator as remove_rs2
from drivers.p24 import P24
from drivers.rehastim2 import RehaStim2
from protocols import sciencemode4 as sm4

_names = itertools.count()


class Boom(StimulatorFault):
    pass


def make(listener=None) -> tuple[FaultReporter, list, ManualClock]:
    clock = ManualClock(5.0)
    seen: list = []
    reporter: FaultReporter = FaultReporter(clock, lambda: listener or seen.append)
    return reporter, seen, clock


def free_elsewhere(lock) -> bool:
    """`lock` can be taken by another thread (this thread does not hold it)."""
    got: list[bool] = []

    def probe() -> None:
        ok = lock.acquire(timeout=0.5)
        got.append(ok)
        if ok:
            lock.release()

    t = threading.Thread(target=probe)
    t.start()
    t.join()
    return got == [True]


def test_a_fault_outside_any_lock_reaches_the_listener_at_once_and_is_stamped() -> None:
    reporter, seen, _clock = make()
    fault = Boom("x")
    reporter.report(fault, pending=False)
    assert seen == [fault] and fault.time == 5.0 and reporter.history == [fault]
    reporter.raise_pending()  # not pending: nothing raised


def test_a_fault_under_a_held_lock_waits_for_its_release() -> None:
    lock = threading.Lock()
    states: list[bool] = []
    reporter, _seen, _ = make(lambda f: states.append(free_elsewhere(lock)))
    with reporter.holding(lock):
        reporter.report(Boom("under the lock"), pending=True)
        assert states == [] and reporter.deferring
    assert states == [True] and not reporter.deferring


def test_nested_locks_defer_until_the_outermost_release() -> None:
    send, read = threading.RLock(), threading.Lock()
    reporter, seen, _ = make()
    with reporter.holding(send):
        with reporter.holding(read):
            reporter.report(Boom("a"), pending=False)
        assert seen == []  # the send lock is still held
        with reporter.holding(send):  # re-entry of an RLock
            reporter.report(Boom("b"), pending=False)
        assert seen == []
    assert [str(f) for f in seen] == ["a", "b"]


def test_a_fault_raised_under_the_lock_still_reaches_the_listener() -> None:
    lock = threading.Lock()
    reporter, seen, _ = make()
    fault = Boom("link lost")
    with pytest.raises(Boom), reporter.holding(lock):
        reporter.report(fault, pending=False)
        raise fault
    assert seen == [fault] and free_elsewhere(lock)


def test_another_thread_is_not_deferred_by_this_threads_lock() -> None:
    lock = threading.Lock()
    where: list[str] = []
    reporter, _, _ = make(lambda f: where.append(threading.current_thread().name))
    with reporter.holding(lock):
        t = threading.Thread(target=reporter.report, args=(Boom("b"), False), name="other")
        t.start()
        t.join()
        assert where == ["other"]


def test_pending_raises_the_oldest_once_and_a_raising_listener_is_contained() -> None:
    def bad(fault: StimulatorFault) -> None:
        raise RuntimeError("listener bug")

    reporter, _, _ = make(bad)
    first, second = Boom("first"), Boom("second")
    reporter.report(first, pending=True)
    reporter.report(second, pending=True)
    assert reporter.has_pending
    with pytest.raises(Boom) as info:
        reporter.raise_pending()
    assert info.value is first and not reporter.has_pending
    reporter.raise_pending()
    assert reporter.history == [first, second]


def test_notify_inside_holding_waits() -> None:
    reporter, seen, _ = make()
    with reporter.holding(threading.Lock()):
        reporter.report(Boom("a"), pending=False)
        reporter.notify()
        assert seen == []
    assert len(seen) == 1


# ---- the drivers: the send lock is one of the locks ------------------------------------------
def test_rehastim2_on_fault_runs_after_the_send_lock_of_a_failed_stop_write() -> None:
    clock = ManualClock(100.0)
    name = f"faults-rs2-{next(_names)}"
    emulator = create_rs2(name, clock=clock, latency=Latency.none())
    free: list[bool] = []
    drv = RehaStim2(f"mock-rehastim2://{name}", clock)
    drv.on_fault = lambda f: free.append(free_elsewhere(drv._send_lock))
    try:
        drv.connect()
        drv.configure([1], 25)
        emulator.disconnect()  # the e-stop's write is the first to hit the vanished port
        with pytest.raises(StimulatorLinkLost):
            drv.emergency_stop()
        assert free == [True]
    finally:
        drv.close()
        remove_rs2(name)


def test_p24_on_fault_runs_after_the_send_lock_of_a_failed_update_write() -> None:
    clock = ManualClock()
    name = f"faults-p24-{next(_names)}"
    emulator = create_p24(name, clock)
    free: list[bool] = []
    drv = P24(f"mock-p24://{name}", clock)
    drv.on_fault = lambda f: free.append(free_elsewhere(drv._send_lock))
    try:
        drv.connect()
        drv.configure([1], 25.0)
        emulator.disconnect()
        with pytest.raises(StimulatorLinkLost):
            drv.update([ChannelStimulation(1, 200, 30)])
        assert free == [True]
    finally:
        drv.close()
        remove_p24(name)


def test_p24_on_fault_may_stop_the_device_when_the_poll_reports_a_channel_error() -> None:
    # The fault is found under the read lock (an answer being dispatched); the listener's stop()
    # waits for its own answer through that lock: it must run after the release.
    clock = ManualClock()
    name = f"faults-p24-{next(_names)}"
    emulator = create_p24(name, clock)
    drv = P24(f"mock-p24://{name}", clock)
    stopped: list[type] = []

    def on_fault(fault: StimulatorFault) -> None:
        drv.stop()
        stopped.append(type(fault))

    drv.on_fault = on_fault
    try:
        drv.connect()
        drv.configure([1], 25.0)
        for _ in range(5):
            drv.update([ChannelStimulation(1, 200, 30)])
            drv.service(clock.advance(0.01))
        emulator.inject_channel_error(1, sm4.ChannelState.ELECTRODE_ERROR)
        with pytest.raises(StimulationErrorFault):
            for _ in range(20):
                drv.service(clock.advance(0.01))
        assert StimulationErrorFault in stopped
        assert emulator.received()[-1].command in (sm4.Command.ML_UPDATE, sm4.Command.ML_STOP)
        assert not emulator.stimulating
    finally:
        drv.close()
        remove_p24(name)
