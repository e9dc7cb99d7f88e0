"""What the tests share: genotypes with known behaviour, a count of JAX traces."""

import jax
import numpy as np

_TRACES = {"count": 0}


def _count_traces(event: str, duration: float, **kwargs: object) -> None:
    if event == "/jax/core/compile/jaxpr_trace_duration":
        _TRACES["count"] += 1


jax.monitoring.register_event_duration_secs_listener(_count_traces)


def trace_count() -> int:
    """jaxpr traces of this process so far (every compilation starts with one): equal before and
    after a stretch of code means nothing was (re)compiled in it."""
    return _TRACES["count"]


def tripod_params(pitch_shift: float = 0.25, amplitude: float = 1.0) -> np.ndarray:
    """A tripod gait (legs 0, 2, 4 against 1, 3, 5) that walks forward for shift 0.25, backward for 0.75.

    Left legs (3, 4, 5) get their hip signal half a period apart from the right legs, so the
    hip swings of both sides push the body the same way instead of turning it.
    """
    params = np.zeros(36, np.float32)
    for leg in range(6):
        tripod = 0.0 if leg % 2 == 0 else 0.5
        side = 0.5 if leg >= 3 else 0.0
        params[6 * leg : 6 * leg + 3] = (amplitude, (tripod + side) % 1.0, 0.5)
        params[6 * leg + 3 : 6 * leg + 6] = (amplitude, (tripod + pitch_shift) % 1.0, 0.5)
    return params


def still_params() -> np.ndarray:
    """Zero amplitudes: the robot holds its neutral stance."""
    return np.zeros(36, np.float32)
