"""Fixtures shared by the test modules (plain helpers and tiny run sizes: ``rollouts.py``)."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator

import pytest
import torch


@pytest.fixture(scope="module")
def one_thread() -> Iterator[None]:
    """Small networks on a shared 2-core machine: a second thread only adds contention."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def error_line(capsys: pytest.CaptureFixture[str]) -> Callable[[], str]:
    """What a command printed to stderr, checked to be the one ``error: ...`` line it must be."""

    def read() -> str:
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        assert err[0].startswith("error: ")
        return err[0]

    return read


EXIT_STATUS = pytest.StashKey[int]()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    session.config.stash[EXIT_STATUS] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    """Exit with the suite's status without the interpreter's teardown. The suite starts and
    stops several Ray sessions in this process (sweeps, the two-node cluster), and Ray's core
    worker threads can outlive ``ray.shutdown()`` (ray-project/ray#31145): the teardown then
    segfaulted now and then, after every test had passed and the summary was printed (CI:
    "457 passed", then exit 139). Nothing is left to write by now; the output is flushed."""
    if EXIT_STATUS in config.stash:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(config.stash[EXIT_STATUS])
