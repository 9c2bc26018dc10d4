"""pytest plugin (make test loads it: -p tests.fixture_groups, with --dist loadgroup): the tests
of a module that use one of its module-scoped fixtures run on one xdist worker, so that the
fixture (often a long FreeFEM run) is computed once. Plain load scheduling hands consecutive
tests to both workers, and each worker then builds the fixture again. A test that has an
xdist_group mark of its own keeps it (tests sharing a run across files, tests/regression.py).
The groups are handed out first and the single tests after them: a group runs on one worker
from start to end, so a long one handed out last would leave the other worker idle while it
runs; the singles fill both workers' ends evenly."""
import pytest

SHARED_SCOPES = ("module", "package", "session")


def shared_fixture_module(item):
    """The file of the test when it uses a shared fixture defined there (or in a conftest), else None."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    for name in item.fixturenames:
        defs = info.name2fixturedefs.get(name)
        # builtin fixtures (tmp_path_factory) have no baseid: they cost nothing to share
        if defs and defs[-1].scope in SHARED_SCOPES and defs[-1].baseid:
            return item.nodeid.split("::")[0]
    return None


def group_names(item):
    return sorted({str(m.args[0] if m.args else m.kwargs.get("name", "default"))
                   for m in item.iter_markers("xdist_group")})


def tag_with_group(item):
    """The worker's test id with its group, nodeid@group, which the loadgroup scheduler reads.
    xdist writes it into item._nodeid, which pytest 9 no longer reads the id from (Node.nodeid
    is str(item._id)): without this every test is a group of its own."""
    names = group_names(item)
    if names and "@" not in item.nodeid.rpartition("]")[2]:
        from _pytest.nodeid import coerce_node_id
        item._id = coerce_node_id(f"{item.nodeid}@{'_'.join(names)}")


@pytest.hookimpl(tryfirst=True)   # before xdist's worker reads the marks
def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            module = shared_fixture_module(item)
            if module:
                item.add_marker(pytest.mark.xdist_group(f"fixtures-of-{module}"))
    # (a stable sort: each group keeps its tests' order; the same order on every worker)
    items.sort(key=lambda item: not group_names(item))
    if hasattr(config, "workerinput") and config.getvalue("loadgroup"):
        for item in items:
            tag_with_group(item)
