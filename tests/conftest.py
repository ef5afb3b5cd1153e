"""What every test process sets up, and how make test's pool schedules the tests.

- scipy, the tests' oracle, is on this process's path only (`.venv/oracles`, Makefile).
- Every test sees the default install's robot: no Gen3 meshes (vdc_core/meshes.py), also on
  a machine where `wmm meshes fetch` has put them in the user's cache. The mesh tests point
  WMM_MESH_DIR at their own synthetic set (tests/plant_sim/test_meshes.py).
- The pool's order and its groups (`pytest_collection_modifyitems`; docs/verification.md)."""

from __future__ import annotations

import os
import sys

import pytest

# scipy, an oracle of the tests, is beside the venv (Makefile): on this process's path only,
# not on the path of the processes the tests start (pyproject.toml says why).
_ORACLES = os.path.join(sys.prefix, "oracles")
if os.path.isdir(_ORACLES) and _ORACLES not in sys.path:
    sys.path.append(_ORACLES)

os.environ["WMM_MESH_DIR"] = os.path.join(os.path.dirname(os.path.abspath(__file__)), ".no-gen3-meshes")


# make test's pool (-n 2 --dist loadgroup --no-loadscope-reorder) takes work in collection
# order, one test (or xdist group) at a time: the long in-process runs first, so that the
# many short tests fill the tail of both workers instead of one long run ending alone.
_FIRST = ("cpu", "lockstep", "slow")


def _rank(item: pytest.Item) -> int:
    return next((i for i, m in enumerate(_FIRST) if item.get_closest_marker(m)), len(_FIRST))


def _shares_a_module_fixture(item: pytest.Item) -> bool:
    info = getattr(item, "_fixtureinfo", None)
    return info is not None and any(defs[-1].scope == "module" for defs in info.name2fixturedefs.values())


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        # a file's tests on one worker where they share a module fixture's run, and a lockstep
        # file's (as --dist loadfile did): split over two workers, the fixture would run twice
        grouped = item.get_closest_marker("xdist_group")
        if not grouped and (item.get_closest_marker("lockstep") or _shares_a_module_fixture(item)):
            item.add_marker(pytest.mark.xdist_group(f"file:{item.nodeid.split('::')[0]}"))
    items.sort(key=_rank)  # stable: within a rank the files' own order
