"""Engine requirements for tests.

A test that needs LAMMPS (the Python module) or LIGGGHTS (the ``liggghts`` executable) either carries
the marker ``@pytest.mark.lammps`` / ``@pytest.mark.liggghts`` or asks for the fixture
``requires_lammps`` / ``requires_liggghts``. When the engine is absent the test is SKIPPED with the
reason outside CI and FAILS when the environment variable ``CI`` is set, so CI never passes by
silently skipping the engine tests.
"""

import os

import pytest

from hybridgran import engines


def _need(engine, available, install):
    if available:
        return
    reason = f"{engine} not available ({install})"
    if os.environ.get("CI"):
        pytest.fail(f"{reason}; CI is set, so engine tests must run")
    pytest.skip(reason)


def need_lammps():
    _need("LAMMPS", engines.get("lammps").available(), "pip install 'lammps[mpi]'")


def need_liggghts():
    _need("LIGGGHTS", engines.get("liggghts").available(), "no 'liggghts' executable ($HYBRIDGRAN_LIGGGHTS, PATH)")


@pytest.fixture
def requires_lammps():
    need_lammps()


@pytest.fixture
def requires_liggghts():
    need_liggghts()


def pytest_runtest_setup(item):
    if item.get_closest_marker("lammps"):
        need_lammps()
    if item.get_closest_marker("liggghts"):
        need_liggghts()
