"""Tests of rfqd_jax.qd; :func:`count_compiles` is shared by the modules here."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import jax

_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


@contextlib.contextmanager
def count_compiles() -> Iterator[Callable[[], int]]:
    """Count XLA backend compilations inside the block; yields a function returning the count."""
    events: list[str] = []

    def listener(name: str, _duration: float, **_kwargs: object) -> None:
        if name == _COMPILE_EVENT:
            events.append(name)

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield lambda: len(events)
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
