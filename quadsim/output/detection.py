"""Fault detection and isolation, read from a run's log: delays, estimate errors, false alarms.

Only for controllers that estimate rotor effectiveness (the log's
``effectiveness_estimate`` and ``fault_detected``; NaN otherwise).  The truth is the log's
``effectiveness`` (never shown to the controller).
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: the estimate is compared with the truth this long after each fault [s]
ESTIMATE_DELAY_S = 2.0
#: tracking: the first time after a fault the estimate is within this of the truth
TRACKING_TOLERANCE = 0.05


def detection_metrics(log: dict[str, np.ndarray], faults: tuple[tuple[int, int, float, float], ...]) -> dict[str, Any] | None:
    """``metrics.json["fault_detection"]``, or None when the controller has no estimator.

    ``faults`` are the run's ``(quad, rotor, effectiveness, time)``, 1-based.  The answer's
    ``faults`` (in that order): ``detected``; ``detection_delay_s`` (first rising flag on that
    rotor at or after the fault; 0 when the rotor was already flagged by an earlier fault of
    its own); ``tracking_delay_s`` (first time the estimate is within 0.05 of the truth);
    ``estimate_error_2s`` (``|ρ̂ − ρ|`` 2 s after the fault, None if the log ends first).
    ``false_detections``: every flag raised on a rotor while it was healthy (true ρ = 1),
    with its time.  ``worst_detection_delay_s``: the longest delay (None when a fault went
    undetected or there are none), ``n_undetected`` the faults never flagged.
    """
    est = log.get("effectiveness_estimate")
    if est is None or log["t"].size == 0 or not np.isfinite(est).any():
        return None
    t, truth = log["t"], log["effectiveness"]
    flags = np.nan_to_num(log["fault_detected"]) > 0.5
    rising = flags & ~np.concatenate([np.zeros_like(flags[:1]), flags[:-1]], axis=0)
    entries = []
    for quad, rotor, effectiveness, time in faults:
        i, j = quad - 1, rotor - 1
        after = t >= time - 1e-9
        k0 = int(np.argmax(after)) if after.any() else None
        entry: dict[str, Any] = {"quad": quad, "rotor": rotor, "effectiveness": effectiveness, "time_s": time}
        if k0 is None:
            entry.update(detected=False, detection_delay_s=None, tracking_delay_s=None, estimate_error_2s=None)
            entries.append(entry)
            continue
        if flags[k0, i, j] and k0 > 0 and flags[k0 - 1, i, j]:
            delay = 0.0
        else:
            up = np.flatnonzero(rising[k0:, i, j])
            delay = float(t[k0 + up[0]] - time) if up.size else None
        close = np.flatnonzero(np.abs(est[k0:, i, j] - truth[k0:, i, j]) <= TRACKING_TOLERANCE)
        k2 = np.flatnonzero(t >= time + ESTIMATE_DELAY_S - 1e-9)
        entry.update(
            detected=delay is not None,
            detection_delay_s=delay,
            tracking_delay_s=float(t[k0 + close[0]] - time) if close.size else None,
            estimate_error_2s=float(abs(est[k2[0], i, j] - truth[k2[0], i, j])) if k2.size else None,
        )
        entries.append(entry)
    healthy = truth >= 1.0 - 1e-12
    false = [{"quad": int(i) + 1, "rotor": int(j) + 1, "time_s": float(t[k])} for k, i, j in zip(*np.nonzero(rising & healthy))]
    delays = [e["detection_delay_s"] for e in entries]
    undetected = sum(d is None for d in delays)
    return {
        "faults": entries,
        "false_detections": false,
        "n_false_detections": len(false),
        "worst_detection_delay_s": max(delays) if delays and not undetected else None,
        "n_undetected": undetected,
    }
