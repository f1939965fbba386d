"""Test configuration: float64 by default, so references can be compared to ~1e-12.

Float32 behaviour is tested by passing float32 arrays explicitly: jaxkin keeps the
dtype of floating inputs.
"""

import jax
import pytest

jax.config.update("jax_enable_x64", True)


def _starts_early(item) -> bool:
    return getattr(getattr(item, "module", None), "start_early", None) is not None


def pytest_collection_modifyitems(items):
    """The modules that start subprocesses run last (in their order): by the time their
    fixtures wait for the results, the subprocesses have run beside everything else."""
    items.sort(key=_starts_early)  # stable: the order within each group is kept


def pytest_collection_finish(session):
    """Start the selected modules' subprocesses now (each module's `start_early()`).

    XLA compiles on one thread, so while this process compiles the in-process tests one
    of the two cores would idle; the examples, the demo and the two-device run use it
    instead (at a lower priority, so that they never hold this process back), and their
    fixtures only collect the results. `start_early` returns the same
    handle when called again (by its fixture), so a module run alone starts it there.
    """
    if session.config.option.collectonly:
        return
    started = set()
    for item in session.items:
        if _starts_early(item) and item.module not in started:
            started.add(item.module)
            item.module.start_early()


@pytest.fixture
def cuda_lowering(monkeypatch):
    """Lowering a Pallas kernel for CUDA on a machine without a GPU (`jax.export` with
    platforms=["cuda"]): from jax 0.11, Pallas asks the default device which GPU it is
    (`gpu_info.get_gpu_info`); here the answer is an H100's. jax 0.10 asks nothing."""
    from jax._src.pallas.triton import pallas_call_registration as registration

    lib = getattr(registration, "gpu_info_lib", None)  # where it lives moves by version
    if lib is not None:
        h100 = lib.get_gpu_info_from_version(lib.GpuVersion.H100)
        monkeypatch.setattr(lib, "get_gpu_info", lambda: h100)
