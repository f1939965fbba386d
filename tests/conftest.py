"""Test configuration: float64 by default, so references can be compared to ~1e-12.

Float32 behaviour is tested by passing float32 arrays explicitly: jaxkin keeps the
dtype of floating inputs.
"""

import jax

jax.config.update("jax_enable_x64", True)


def pytest_collection_finish(session):
    """Start the selected modules' subprocesses now (each module's `start_early()`).

    XLA compiles on one thread, so while this process compiles the in-process tests one
    of the two cores would idle; the examples, the demo and the two-device run use it
    instead, and their fixtures only collect the results. `start_early` returns the same
    handle when called again (by its fixture), so a module run alone starts it there.
    """
    started = set()
    for item in session.items:
        module = getattr(item, "module", None)
        start = getattr(module, "start_early", None)
        if start is not None and module not in started:
            started.add(module)
            start()
