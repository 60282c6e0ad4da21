"""The README's test command hands whole files to its workers, the longest first (conftest.py):
the list names test files that exist, and the order keeps each file's own (random) order."""

from __future__ import annotations

from types import SimpleNamespace

from conftest import LONGEST_FIRST, REPO, pytest_collection_modifyitems


def test_the_longest_first_are_test_files_that_exist_each_once() -> None:
    assert len(set(LONGEST_FIRST)) == len(LONGEST_FIRST)
    for path in LONGEST_FIRST:
        assert path.startswith("tests/test_") and (REPO / path).is_file(), path


def test_a_worker_runs_the_longest_files_first_each_in_its_own_order() -> None:
    first, second = LONGEST_FIRST[:2]
    ids = ["tests/test_z.py::a", f"{second}::b", f"{first}::c", "tests/test_z.py::d", f"{first}::a"]
    items = [SimpleNamespace(nodeid=nodeid) for nodeid in ids]
    pytest_collection_modifyitems(SimpleNamespace(workerinput={}), items)
    assert [item.nodeid for item in items] == [
        f"{first}::c",
        f"{first}::a",
        f"{second}::b",
        "tests/test_z.py::a",
        "tests/test_z.py::d",
    ]
    alone = [SimpleNamespace(nodeid=nodeid) for nodeid in ids]
    pytest_collection_modifyitems(SimpleNamespace(), alone)  # one process: left as collected
    assert [item.nodeid for item in alone] == ids
