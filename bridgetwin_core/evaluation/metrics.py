"""Summary figures of distance distributions (the paper's Tables 5, 7 and 8)."""

from __future__ import annotations

import numpy as np

#: The paper's "matched" thresholds (Table 7), metres, with their JSON keys.
THRESHOLDS = (("10cm", 0.10), ("7.5cm", 0.075), ("5cm", 0.05), ("2.5cm", 0.025))


def pct_within(d: np.ndarray) -> dict[str, float]:
    """Percentage of distances below 10, 7.5, 5 and 2.5 cm (paper Table 7)."""
    d = np.asarray(d, dtype=np.float64)
    if d.size == 0:
        return {k: float("nan") for k, _ in THRESHOLDS}
    return {k: float(100.0 * np.count_nonzero(d < t) / d.size) for k, t in THRESHOLDS}


#: Distances beyond this (metres) are counted as gross outliers beside the maximum, so that one
#: stray point does not make the headline extreme.
GROSS_DISTANCE = 1.0


def distance_stats(d) -> dict:
    """n, mean, rms, std, median, p95, p99, max (metres), ``n_beyond_1m`` (how many distances
    exceed :data:`GROSS_DISTANCE`) and pct_within of distances ``d`` ((n,) float, metres).

    ``max`` and the Hausdorff distance built from it are set by a single stray point; ``p99`` and
    ``n_beyond_1m`` are the robust extremes to read beside them."""
    d = np.asarray(d, dtype=np.float64).reshape(-1)
    if d.size == 0:
        nan = float("nan")
        return {"n": 0, "mean": nan, "rms": nan, "std": nan, "median": nan, "p95": nan,
                "p99": nan, "max": nan, "n_beyond_1m": 0, "pct_within": pct_within(d)}
    return {"n": int(d.size), "mean": float(d.mean()), "rms": float(np.sqrt(np.mean(d * d))),
            "std": float(d.std()), "median": float(np.median(d)),
            "p95": float(np.percentile(d, 95)), "p99": float(np.percentile(d, 99)),
            "max": float(d.max()), "n_beyond_1m": int(np.count_nonzero(d > GROSS_DISTANCE)),
            "pct_within": pct_within(d)}


def c2c_pair(model_to_real, real_to_model) -> dict:
    """Both directions, C2C = the larger of the two means (paper Eq. 12), and the Hausdorff
    distance (Eq. 8: the larger of the two maxima)."""
    a = distance_stats(model_to_real)
    b = distance_stats(real_to_model)
    means = [x for x in (a["mean"], b["mean"]) if np.isfinite(x)]
    maxes = [x for x in (a["max"], b["max"]) if np.isfinite(x)]
    return {"model_to_real": a, "real_to_model": b,
            "c2c": float(max(means)) if means else float("nan"),
            "hausdorff": float(max(maxes)) if maxes else float("nan")}
