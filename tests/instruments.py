"""A shared test instrument: JAX's own trace and compile events (`jax.monitoring`)."""

import contextlib

from jax import monitoring

TRACE = "/jax/core/compile/jaxpr_trace_duration"
COMPILE = "/jax/core/compile/backend_compile_duration"


@contextlib.contextmanager
def compile_events():
    """Collects (event, function name) for every trace and backend compile inside."""
    seen = []

    def listener(event, duration, **kwargs):
        if event in (TRACE, COMPILE):
            seen.append((event.rsplit("/", 1)[-1], kwargs.get("fun_name")))

    monitoring.register_event_duration_secs_listener(listener)
    try:
        yield seen
    finally:
        monitoring.unregister_event_duration_listener(listener)
