import pytest
import ray


@pytest.fixture(scope="module")
def local_ray():
    """A small local Ray for a test module (the jobs' own init_ray then joins it)."""
    ray.init(
        num_cpus=2, object_store_memory=256 * 1024 * 1024, include_dashboard=False, configure_logging=False
    )
    yield
    ray.shutdown()
