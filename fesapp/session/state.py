"""The session state machine (issue 5): which step may follow which.

setup -> calibration -> ready -> trial -> reset interval -> ready ... -> ended; from any state
an e-stop or a fault goes to safe stop, which only an explicit re-arm by the therapist leaves.
"""

from __future__ import annotations

import enum


class State(enum.Enum):
    SETUP = "setup"
    CALIBRATION = "calibration"
    READY = "ready"
    TRIAL = "trial"
    RESET_INTERVAL = "reset interval"
    SAFE_STOP = "safe stop"
    ENDED = "ended"


ALLOWED: dict[State, frozenset[State]] = {
    State.SETUP: frozenset({State.CALIBRATION, State.READY, State.ENDED}),
    State.CALIBRATION: frozenset({State.RESET_INTERVAL, State.READY, State.ENDED}),
    State.READY: frozenset({State.TRIAL, State.CALIBRATION, State.ENDED}),
    State.TRIAL: frozenset({State.RESET_INTERVAL}),
    State.RESET_INTERVAL: frozenset({State.READY, State.ENDED}),
    State.SAFE_STOP: frozenset({State.READY, State.ENDED}),  # READY only through rearm()
    State.ENDED: frozenset(),
}


class TransitionError(RuntimeError):
    """A step out of order (e.g. starting a trial while in safe stop)."""


class StateMachine:
    def __init__(self) -> None:
        self.state = State.SETUP
        self.history: list[tuple[State, State, str]] = []

    def go(self, target: State, reason: str = "") -> None:
        if target is State.SAFE_STOP:
            self.safe_stop(reason)
            return
        if target not in ALLOWED[self.state]:
            raise TransitionError(f"cannot go from {self.state.value} to {target.value}")
        if self.state is State.SAFE_STOP and reason != "rearm" and target is State.READY:
            raise TransitionError("leaving safe stop needs an explicit re-arm by the therapist")
        self._move(target, reason)

    def safe_stop(self, reason: str) -> None:
        """Allowed from every state but ended (a stop after the end changes nothing)."""
        if self.state is not State.ENDED:
            self._move(State.SAFE_STOP, reason)

    def rearm(self) -> None:
        if self.state is not State.SAFE_STOP:
            raise TransitionError(f"nothing to re-arm: the session is {self.state.value}")
        self._move(State.READY, "rearm")

    def _move(self, target: State, reason: str) -> None:
        self.history.append((self.state, target, reason))
        self.state = target
