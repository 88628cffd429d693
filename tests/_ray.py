"""A local Ray with 2 CPUs for the Ray tests (``from _ray import local_ray``), shut down after
the module: its raylet, GCS and worker processes end with ``ray.shutdown``."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    pytest.importorskip("pyarrow")
    from workbench.distributed import ray_init

    if ray.is_initialized():  # a Ray left by another module: start from a clean one
        ray.shutdown()
    ray_init(num_cpus=2)
    assert ray.cluster_resources().get("CPU") == 2
    yield ray
    ray.shutdown()
    assert not ray.is_initialized()
