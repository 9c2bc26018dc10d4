"""pytest plugin (make test loads it: -p tests.fixture_groups, with --dist loadgroup): the tests
of a module that use one of its module-scoped fixtures run on one xdist worker, so that the
fixture (often a long FreeFEM run) is computed once. Plain load scheduling hands consecutive
tests to both workers, and each worker then builds the fixture again. A test that has an
xdist_group mark of its own keeps it (tests sharing a run across files, tests/regression.py)."""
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


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            module = shared_fixture_module(item)
            if module:
                item.add_marker(pytest.mark.xdist_group(f"fixtures-of-{module}"))
