"""Latency and jitter figures of a run, for the summaries and the logs' `timing` record."""

import math
import random

import numpy as np


class Samples:
    """Wall-time samples of a run of any length in bounded memory: the maximum exactly, the median
    and the 99th percentile from a uniform reservoir of at most `capacity` samples (Algorithm R,
    seeded: the same samples give the same figures). Up to `capacity` samples (200 s of lockstep at
    dt = 10 ms) the figures are those of the whole list. The reservoir is allocated whole at the
    start (160 KB): a list of floats grew by 32 bytes a sample, ~0.6 MB of the controller's 100-s
    lockstep run for its two of them, and read as a leak in its RSS."""

    def __init__(self, capacity: int = 20_000):
        self.capacity, self.count, self.max = capacity, 0, None
        self._values = np.empty(capacity)
        self._random = random.Random(0)

    def append(self, value: float) -> None:
        self.count += 1
        self.max = value if self.max is None or value > self.max else self.max
        if self.count <= self.capacity:
            self._values[self.count - 1] = value
        elif (i := self._random.randrange(self.count)) < self.capacity:
            self._values[i] = value

    @property
    def reservoir(self) -> np.ndarray:
        """The samples kept (all of them, up to `capacity`)."""
        return self._values[:min(self.count, self.capacity)]

    def __len__(self) -> int:
        return self.count


class Intervals(Samples):
    """The intervals between successive event times (the bounded form of `np.diff(times)`)."""

    def __init__(self, capacity: int = 20_000):
        super().__init__(capacity)
        self._last = None

    def append(self, when: float) -> None:
        if self._last is not None:
            super().append(when - self._last)
        self._last = when


def spread(samples_s) -> dict[str, float | None]:
    """Median, 99th percentile and maximum of wall-time samples (a sequence or `Samples`), in ms
    (None when there are none)."""
    if isinstance(samples_s, Samples):
        if not samples_s.count:
            return {"median": None, "p99": None, "max": None}
        ordered = np.sort(samples_s.reservoir * 1e3)
        return {"median": _median(ordered), "p99": _quantile(ordered, 0.99), "max": float(samples_s.max * 1e3)}
    if not len(samples_s):
        return {"median": None, "p99": None, "max": None}
    ordered = np.sort(np.asarray(samples_s) * 1e3)
    return {"median": _median(ordered), "p99": _quantile(ordered, 0.99), "max": float(ordered[-1])}


# np.median and np.percentile would give these figures, but both first check for a masked array,
# which imports numpy.ma: ~30 ms quiet (70-120 ms measured under load) at the end of every process's
# run. The same values by the same arithmetic (tests/test_tracking_figures.py holds them equal):


def _median(ordered: np.ndarray) -> float:
    """np.median of sorted values: the middle one, or the mean of the middle two."""
    half = len(ordered) // 2
    return float(ordered[half]) if len(ordered) % 2 else float((ordered[half - 1] + ordered[half]) / 2)


def _quantile(ordered: np.ndarray, q: float) -> float:
    """np.quantile(values, q) of sorted values, its default ("linear") method: the virtual index
    (n - 1) q, and numpy's lerp between its neighbours (from the upper one when the weight >= 0.5)."""
    at = (len(ordered) - 1) * q
    below = math.floor(at)
    if at >= len(ordered) - 1:
        return float(ordered[-1])
    a, b, weight = float(ordered[below]), float(ordered[below + 1]), at - below
    return b - (b - a) * (1 - weight) if weight >= 0.5 else a + (b - a) * weight


def timing_record(figures: dict[str, dict]) -> dict[str, str]:
    """The figures flattened for an MCAP metadata record (string keys and values)."""
    return {f"{name}_{k}": f"{v:.6g}" for name, spread_ in figures.items() for k, v in spread_.items() if v is not None}
