"""Fixtures of the sweep tests."""

from __future__ import annotations

import asyncio
import multiprocessing.resource_tracker

import pytest


@pytest.fixture(scope="module")
def dask_process_services() -> None:
    """Start what Dask and multiprocessing keep for the life of the process, before a test's
    leak check takes stock: multiprocessing's resource tracker (a child process and its pipe,
    started by the first process a LocalCluster spawns) and Dask's offload thread (started by
    the first message it serialises off the event loop). Left running by design, they are no
    test's leak; what the test itself starts is still checked."""
    distributed = pytest.importorskip("distributed")
    multiprocessing.resource_tracker.ensure_running()
    asyncio.run(distributed.utils.offload(lambda: None))
