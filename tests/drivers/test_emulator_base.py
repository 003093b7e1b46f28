"""The emulators' shared plumbing (drivers/mock/emulator_base.py) and the answer latency set from
the URL (`mock-rehastim2://NAME?latency_ms=10-24&tail=0.01&max_ms=100&seed=3`, the same for
mock-p24://). The default latency is the vendor's (ScienceMode2 v1.24 section 2.3: answers
within 100 ms, on average < 20 ms, 10-24 ms execution latency)."""

from __future__ import annotations

import itertools

import pytest
import serial

import drivers.mock  # noqa: F401  (registers the URL schemes)
from drivers.base import ManualClock
from drivers.errors import StimulatorLinkLost
from drivers.mock import p24 as p24_mock
from drivers.mock import rehastim2 as rs2_mock
from drivers.mock.emulator_base import AnswerQueue, Latency, Registry
from drivers.mock.serial_url import latency_from_query, parse_url
from drivers.p24 import P24
from drivers.p24.link import SERIAL_SETTINGS
from drivers.rehastim2 import RehaStim2
from protocols import sciencemode4 as sm4

_names = itertools.count()
VENDOR = rs2_mock.RehaStim2Emulator.DEFAULT_LATENCY
P24_LINE = {k: v for k, v in SERIAL_SETTINGS.items() if k != "rtscts"}


def test_an_in_order_queue_never_lets_an_answer_overtake_an_earlier_one() -> None:
    q: AnswerQueue[str] = AnswerQueue(in_order=True, start=0.0)
    assert q.push(0.050, "slow") == 0.050
    assert q.push(0.010, "fast") == 0.050  # held until the earlier one is out
    assert q.next_due == 0.050 and q.pop_next() == "slow" and q.pop_next() == "fast"


def test_an_unordered_queue_keeps_each_answers_time() -> None:
    q: AnswerQueue[str] = AnswerQueue(in_order=False)
    q.push(0.082, "init")
    q.push(0.004, "poll")
    assert q.next_due == 0.004
    assert q.pop_ready(0.01) == ["poll"] and len(q) == 1
    assert q.pop_ready(0.1) == ["init"] and q.next_due is None


def test_the_registry_names_emulators_and_refuses_a_taken_or_bad_name() -> None:
    reg: Registry[rs2_mock.RehaStim2Emulator] = Registry(rs2_mock.RehaStim2Emulator, "one")
    clock = ManualClock()
    made = reg.create("a", clock)
    assert reg.get("a") is made and reg.get_or_create("a") == (made, False)
    with pytest.raises(ValueError, match="exists already"):
        reg.create("a", clock)
    for bad in ("", "x/y", "x?y"):
        with pytest.raises(ValueError, match="must be non-empty"):
            reg.create(bad, clock)
    reg.remove("a")
    with pytest.raises(LookupError, match="no emulator named 'a'"):
        reg.get("a")
    assert reg.names() == []


# ---- the latency in the URL -------------------------------------------------------------------
@pytest.mark.parametrize(
    ("query", "expected"),
    [
        ("", None),
        ("latency_ms=10-24&tail=0.01&seed=3", Latency(0.010, 0.024, 0.01, 0.100, 3)),
        ("latency_ms=5", Latency(0.005, 0.005, 0.0, 0.100, 0)),  # exactly 5 ms: no tail
        ("latency_ms=0", Latency(0.0, 0.0, 0.0, 0.100, 0)),
        ("latency_ms=5&tail=0.5", Latency(0.005, 0.005, 0.5, 0.100, 0)),
        ("latency_ms=150-200", Latency(0.150, 0.200, 0.01, 0.200, 0)),  # max follows
        ("tail=0&seed=7", Latency(0.010, 0.024, 0.0, 0.100, 7)),  # the rest: vendor default
        ("max_ms=300&tail=1", Latency(0.010, 0.024, 1.0, 0.300, 0)),
    ],
)
def test_latency_from_the_query(query: str, expected: Latency | None) -> None:
    _, params = parse_url(f"mock-rehastim2://x?{query}" if query else "mock-rehastim2://x",
                          "mock-rehastim2")  # fmt: skip
    got = latency_from_query(params, VENDOR)
    if expected is None:
        assert got is None
    else:
        assert _close(got, expected)


def _close(a: Latency | None, b: Latency) -> bool:
    assert a is not None
    fields = ("typical_min_s", "typical_max_s", "tail_probability", "max_s")
    assert all(getattr(a, f) == pytest.approx(getattr(b, f)) for f in fields), (a, b)
    assert a.seed == b.seed
    return True


@pytest.mark.parametrize(
    ("query", "words"),
    [
        ("latency_ms=abc", "latency_ms must be milliseconds from 0 to 1000, got 'abc'"),
        ("latency_ms=-5", "got '-5'"),
        ("latency_ms=nan", "got 'nan'"),
        ("latency_ms=inf", "got 'inf'"),
        ("latency_ms=2000", "from 0 to 1000, got '2000'"),
        ("latency_ms=", "got ''"),
        ("latency_ms=24-10", "the lower bound is above the upper"),
        ("latency_ms=1-2-3", "A or A-B"),
        ("tail=1.5", "tail must be a probability from 0 to 1, got '1.5'"),
        ("tail=nan", "tail must be a probability"),
        ("latency_ms=10-24&max_ms=20", "max_ms '20' is below the typical latency's upper bound"),
        ("seed=-1", "seed must be an integer"),
        ("seed=x", "seed must be an integer"),
        ("seed=\u00b2", "seed must be an integer"),
        ("seed=4294967296", "seed must be an integer"),
        ("latency=5", "unknown parameter 'latency' (known: latency_ms, tail, max_ms, seed)"),
        ("seed=1&seed=2", "seed is given twice"),
        ("latency_ms", "key=value pairs"),
    ],
)
def test_a_bad_query_is_one_clear_error(query: str, words: str) -> None:
    url = f"mock-rehastim2://bad-{next(_names)}?{query}"
    with pytest.raises(serial.SerialException) as info:
        serial.serial_for_url(url)
    assert words in str(info.value) and "\n" not in str(info.value)
    assert url.split("//")[1].split("?")[0] not in rs2_mock.emulator_names()  # nothing made


def test_a_url_with_a_latency_creates_the_emulator_with_it() -> None:
    name = f"url-new-{next(_names)}"
    port = serial.serial_for_url(f"mock-rehastim2://{name}?latency_ms=3-4&tail=0&seed=9")
    try:
        emulator = rs2_mock.get_emulator(name)
        assert _close(emulator.latency, Latency(0.003, 0.004, 0.0, 0.100, 9))
    finally:
        port.close()
        rs2_mock.remove_emulator(name)


def test_the_same_seed_gives_the_same_latencies() -> None:
    a, b = Latency(seed=3), Latency(seed=3)
    ra, rb = a.sampler(), b.sampler()
    assert [a.draw(ra) for _ in range(50)] == [b.draw(rb) for _ in range(50)]


def test_the_driver_sees_the_latency_the_url_sets_on_an_existing_emulator() -> None:
    # A test's emulator on a ManualClock, created without latency; the URL gives it 30 ms.
    clock = ManualClock(10.0)
    name = f"url-old-{next(_names)}"
    emulator = rs2_mock.create_emulator(name, clock, latency=Latency.none())
    drv = RehaStim2(f"mock-rehastim2://{name}?latency_ms=30", clock)
    try:
        drv.connect()
        drv.configure([1], 25)  # InitChannelListMode waits for its ack
        assert emulator.latency == Latency(0.030, 0.030, 0.0, 0.100, 0)
        assert list(drv.answer_latencies) == [pytest.approx(0.030, abs=0.002)]
        assert emulator.events().count("handshake complete") == 1
    finally:
        drv.close()
        rs2_mock.remove_emulator(name)


def test_the_p24_takes_its_latency_from_the_url_too() -> None:
    clock = ManualClock()
    name = f"url-p24-{next(_names)}"
    emulator = p24_mock.create_emulator(name, clock, timed_answers=True)
    assert emulator.latency == Latency.fixed(0.002)  # the P24 emulator's default
    port = serial.serial_for_url(f"mock-p24://{name}?latency_ms=7", **P24_LINE)
    try:
        assert emulator.latency == Latency(0.007, 0.007, 0.0, 0.007, 0)
        port.write(sm4.encode_message(1, sm4.GetDeviceId()))
        clock.advance(0.0069)
        assert port.in_waiting == 0  # not yet: 7 ms
        clock.advance(0.0002)
        assert port.in_waiting > 0
    finally:
        port.close()
        p24_mock.remove_emulator(name)


def test_a_bad_url_is_a_lost_link_fault_naming_the_url_and_the_value() -> None:
    url = f"mock-rehastim2://drv-{next(_names)}?tail=2"
    drv = RehaStim2(url, ManualClock())
    with pytest.raises(StimulatorLinkLost) as info:
        drv.connect()
    assert str(info.value) == (f"cannot open {url}: tail must be a probability from 0 to 1, "
                               "got '2'")  # fmt: skip
    p24 = P24(url.replace("mock-rehastim2", "mock-p24"), ManualClock())
    with pytest.raises(Exception, match="tail must be a probability"):
        p24.connect()


def test_vendor_default_latency_is_unchanged() -> None:
    # 2.3: 10-24 ms typical, at most 100 ms; a 1 % tail above the typical range
    assert Latency(0.010, 0.024, 0.01, 0.100, 0) == VENDOR
