"""Logs written by hand for the ledger tests, in the layout of a run's ``logs.npz``."""

import numpy as np

#: Sample rate of the synthetic logs, Hz (a run's default logging rate).
RATE_HZ = 100.0


def sample_times(duration=2.0, rate=RATE_HZ):
    """Sample times from 0 to ``duration`` s inclusive at ``rate`` Hz."""
    return np.arange(0.0, duration + 1e-9, 1.0 / rate)


def put(logs, name, t, data):
    """Adds signal ``name`` (``(N,)`` or ``(N, k)`` samples at times ``t``) to ``logs``."""
    data = np.asarray(data, float)
    logs[name] = data[:, None] if data.ndim == 1 else data
    logs[name + ".time"] = t
