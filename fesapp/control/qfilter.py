"""The Q-filter of robust ILC (clinical mode, not in the paper): `u_{k+1} = Q (u_k + L e_k)`
with Q a zero-phase low-pass.

Why: norm-optimal ILC converges monotonically only where the model's phase is within 90 degrees
of the plant's. On a rig the stimulation arrives as pulses at the stimulation frequency (25 Hz:
a held input and a delay of some 20-40 ms that the 100 Hz model does not have), so at the high
frequencies the model is wrong in phase and the learning amplifies them from trial to trial:
on the mock rig the sample-to-sample change of the input grew six-fold over 25 trials and the
session ended with an oscillating stimulation at the pulse-width limit. A reach lasts 2-4 s, so
the movement needs nothing above a few hertz; Q removes what the learning cannot get right.
Zero phase (forward-backward), so Q adds no delay of its own.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


def lowpass(u: np.ndarray, cutoff_hz: float, Ts: float) -> np.ndarray:
    """u (N, channels) through a 2nd-order Butterworth forward and backward (4th order in
    magnitude, zero phase); the ends are extended by odd reflection, so a trial that starts at
    rest (u = 0) and ends held keeps its first and last values."""
    from scipy.signal import sosfiltfilt

    nyquist = 0.5 / Ts
    if not 0 < cutoff_hz < nyquist:
        raise ValueError(f"Q-filter cutoff must be in (0, {nyquist:g}) Hz, got {cutoff_hz!r}")
    sos = _butter(float(cutoff_hz), float(Ts)).copy()  # scipy wants a writable buffer
    u = np.asarray(u, dtype=float)
    return sosfiltfilt(sos, u, axis=0, padtype="odd", padlen=min(u.shape[0] - 1, 60))


@lru_cache(maxsize=8)
def _butter(cutoff_hz: float, Ts: float) -> np.ndarray:
    """The filter's second-order sections, designed once per cutoff and sample time (the
    design costs ~0.5 ms, twice the filtering; a session asks for the same one every trial)."""
    from scipy.signal import butter

    sos = butter(2, cutoff_hz, fs=1.0 / Ts, output="sos")
    sos.setflags(write=False)
    return sos
