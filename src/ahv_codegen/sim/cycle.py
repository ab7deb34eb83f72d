"""Whether the elevator's busyness after the settle is a limit cycle or noise: the height of
the sharpest line of delta_e's spectrum above the broadband level around it.

osc_delta_e (the largest total variation per second over the osc windows, in the compiled
loop) says that delta_e moves; under white sensor noise a settled loop's delta_e moves all the
time without any cycle. A limit cycle is a line in the spectrum: a Welch estimate (Hann
segments of SEGMENT s, half overlapping, of the logged delta_e from osc_settle s after the
switch on, each segment's mean removed) has, at the cycle's frequency, a bin far above the
median of the bins around it (GUARD < |j - k| <= HALF bins away); filtered noise has a smooth
spectrum, its sharpest bin a few times its neighbours. Measured (paper scenario, log every
0.05 s): rbf-dsc's 0.55 Hz cycle at corner 59, Delta 0.2: 1.5e5; rbf-dsc-robust settled under
the conditions table's sensor noise: 2.3-2.6. The bound is [track] osc_line (default 30).
"""

from __future__ import annotations

import numpy as np

SEGMENT = 20.0  # s: Welch segment (0.05 Hz bins), shorter if the span after the settle is
GUARD = 2  # bins next to a line that its leakage (Hann) fills
HALF = 10  # bins each side of a line that make its broadband level
MIN_BINS = 2 * (HALF + 1)  # fewer: no data (None), never a number


def line_ratio(t: np.ndarray, delta_e: np.ndarray, t0: float) -> float | None:
    """The largest ratio of a spectral bin of delta_e (samples at times t, from t0 on) to the
    median of its neighbours; None with too few samples after t0 for a spectrum."""
    x = np.asarray(delta_e, float)[np.asarray(t) >= t0 - 1e-9]
    if len(x) < 2 * MIN_BINS or len(t) < 2:
        return None
    step = float(t[1] - t[0])
    n = min(len(x), int(round(SEGMENT / step)))
    window = np.hanning(n)
    segments = [x[i:i + n] for i in range(0, len(x) - n + 1, max(1, n // 2))]
    power = np.mean([np.abs(np.fft.rfft((g - g.mean()) * window)) ** 2 for g in segments],
                    axis=0)
    best = 0.0
    for k in range(1, len(power)):
        around = [power[j] for j in range(max(1, k - HALF), min(len(power), k + HALF + 1))
                  if abs(j - k) > GUARD]
        level = float(np.median(around))
        if level > 0:
            best = max(best, float(power[k]) / level)
        elif power[k] > 0:
            return float("inf")  # a line over nothing: a pure cycle
    return best
