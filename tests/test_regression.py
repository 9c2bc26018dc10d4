"""Shell regression: small scenes reproduce their stored norms (tests/ref/, see tests/regression.py).

A difference means the numbers changed: if on purpose, `make ref` rewrites the references and
the diff of tests/ref/ goes into the same commit as the change that caused it.
"""
import os

import pytest

from tests import regression
from tests.compare_norms import compare


@pytest.mark.parametrize("name", [pytest.param(name, marks=regression.group(name))
                                  for name in sorted(regression.SCENES)])
def test_norms_match_the_reference(name):
    ref = regression.ref_path(name)
    assert os.path.exists(ref), f"no reference {ref}: run `make ref`"
    run = regression.shared_run(name)
    failures = compare(os.path.join(run.out, "norms.tsv"), ref)
    assert not failures, "\n".join(failures)


def test_the_comparison_catches_a_change(tmp_path):
    """compare_norms must fail when one value moves beyond its tolerance."""
    ref = regression.ref_path("terzaghi-2d")
    with open(ref) as f:
        lines = f.read().splitlines()
    header = lines[0].split("\t")
    k = header.index("pIL2")
    row = lines[2].split("\t")
    row[k] = repr(float(row[k]) * (1 + 1e-4))
    lines[2] = "\t".join(row)
    changed = tmp_path / "norms.tsv"
    changed.write_text("\n".join(lines) + "\n")
    failures = compare(str(changed), ref)
    assert len(failures) == 1 and failures[0].startswith("pIL2")
    assert not compare(ref, ref)



def test_a_run_repeats_itself_bit_for_bit():
    """Norms compared from the shell must not move at round-off between two runs of one code.
    Scotch 7, with which MUMPS orders these Jacobians, orders with several threads by default,
    whose timing changed the pivot order: ced_mumps.cpp gives it one (SCOTCH_PTHREAD_NUMBER=2
    in the environment makes this test fail). The coarse slice's first 10 minutes, twice at
    the same time."""
    import concurrent.futures
    from tools.ffrun import run_scene
    args = ("scenarios/brain-slice-2d.edp", "-geometry", "brain-slice-coarse", "-tEnd", 600, "-snapshots", 300,
            "-vtk", 0)
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        first, second = pool.map(lambda _: run_scene(*args), range(2))
    for name in ("norms.tsv", "newton.tsv"):
        assert open(os.path.join(first.out, name)).read() == open(os.path.join(second.out, name)).read(), name
