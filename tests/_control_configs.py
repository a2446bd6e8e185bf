"""The control configuration the control tests share (the Rust tests' spec too)."""

from __future__ import annotations

import copy


def base_config(**changes) -> dict:
    """The configuration of the shared spec, with top-level keys replaced."""
    cfg = {
        "rate_hz": 100.0,
        "filter": {"cutoff_hz": 5.0},
        "input_scale": 1.0,
        "arm": {
            "forward": {"output": 0, "threshold": 0.2, "gain": 0.5},
            "backward": {"output": 1, "threshold": 0.2, "gain": 0.5},
            "max_velocity": 0.25,
        },
        "hand": {
            "close": {"output": 2, "threshold": 0.2, "gain": 1.5},
            "open": {"output": 3, "threshold": 0.2, "gain": 1.5},
            "max_rate": 1.0,
            "posture_min": 0.0,
            "posture_max": 1.0,
            "initial_posture": 0.0,
        },
        "holding": {"enabled": True, "release_threshold": 0.3},
        "novelty": {"enabled": False, "fallback": False, "threshold_scale": 1.0},
        "adaptation": {
            "enabled": False,
            "rows": 0,
            "time_constant_s": 10.0,
            "max_rate": 0.2,
            "warn_rate": 0.1,
            "max_along": 2.0,
            "max_around": 4.0,
            "spacing": 0.25,
            "fallback": False,
        },
    }
    cfg.update(copy.deepcopy(changes))
    return cfg
