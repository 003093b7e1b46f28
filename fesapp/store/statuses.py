"""Session statuses: the one definition that the store, runner, TUI, reports and CLI use.

- RUNNING: the session is open; its process (recorded on the session) is alive.
- COMPLETED: the session was ended normally (the therapist's `E`, or the headless command
  running all its trials), however many of its trials were aborted by a fault: the trials
  carry their own status, and `describe` counts them ("completed, 2 of 10 trials aborted").
- ABORTED: the session itself was ended by a fault or a safety stop: a lost device link,
  `--on-fault end`, a failed re-arm, quitting or a crash of the UI during the session.
- INTERRUPTED: the process running the session died without closing it (kill, power loss);
  found and marked when the store is next opened, or by `fesapp db check`.

Trials are COMPLETE or ABORTED (TRIAL_STATUSES).
"""

from __future__ import annotations

RUNNING = "running"
COMPLETED = "completed"
ABORTED = "aborted"
INTERRUPTED = "interrupted"
SESSION_STATUSES = (RUNNING, COMPLETED, ABORTED, INTERRUPTED)
# What a session may be ended with by the code running it (INTERRUPTED is set by recovery).
END_STATUSES = (COMPLETED, ABORTED)

TRIAL_COMPLETE = "complete"
TRIAL_ABORTED = "aborted"
TRIAL_STATUSES = (TRIAL_COMPLETE, TRIAL_ABORTED)


def end_status(ended_by_fault: bool) -> str:
    """The status of a session that ends now: ABORTED only if a fault ended the session."""
    return ABORTED if ended_by_fault else COMPLETED


def describe(status: str, n_trials: int, n_aborted: int) -> str:
    """A sentence for a therapist, e.g. 'completed, 1 of 5 trials aborted'."""
    if n_aborted:
        return f"{status}, {n_aborted} of {n_trials} trials aborted"
    return f"{status}, {n_trials} trial{'s' if n_trials != 1 else ''}"
