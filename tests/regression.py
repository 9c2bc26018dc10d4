"""The small scenes whose norms are stored in tests/ref/ for shell regression checks.

python -m tests.regression --update      rerun them and rewrite tests/ref/ (make ref)
python -m tests.regression               rerun them and compare (what tests/test_regression.py does)

Other tests that need the same run take it from shared_run() (one run per test process: such
tests share the xdist group named after the scene, see group()).
"""
import argparse
import functools
import os
import shutil
import sys

from tests.compare_norms import compare
from tools.ffrun import ROOT, run_scene

COARSE_LINE = ("-tEnd", 7200, "-snapshots", 3600, "-hFront", 3e-3, "-hFar", 6e-3,
               "-tolFront", 1, "-tolPressure", 1, "-tolMass", 1)
SCENES = {
    "terzaghi-2d": ("scenarios/verify/terzaghi.edp", ("-nz", 10, "-dtTol", 2e-3, "-tolP", 1, "-tolS", 1), {}),
    "line-source-rigid": ("scenarios/verify/line-source-2d.edp", COARSE_LINE, {}),
    "line-source-deforming-supg": ("scenarios/verify/line-source-2d.edp", COARSE_LINE,
                                   {"withDeformation": 1, "stabilization": "supg"}),
    "brain-slice-coarse": ("scenarios/brain-slice-2d.edp",
                           ("-geometry", "brain-slice-coarse", "-tEnd", 7200, "-snapshots", 3600), {}),
    # two fixed 3-D steps (the error control would start them at 0.01 s: 50 steps)
    "hemisphere-coarse": ("scenarios/hemisphere-3d.edp",
                          ("-geometry", "hemisphere-coarse", "-tEnd", 300, "-snapshots", 150, "-dt0", 150,
                           "-dtMax", 300, "-dtControl", "fixed"), {}),
}


def ref_path(name):
    return os.path.join(ROOT, "tests", "ref", f"{name}.tsv")


def run(name):
    scene, args, defines = SCENES[name]
    return run_scene(scene, *args, defines=defines)


@functools.lru_cache(maxsize=None)
def shared_run(name):
    """run(name) once per process; callers only read it."""
    return run(name)


def group(name):
    """The xdist group of the tests that read shared_run(name): one worker runs them all."""
    import pytest
    return pytest.mark.xdist_group(f"regression-{name}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--update", action="store_true", help="rewrite the references (default: compare)")
    parser.add_argument("names", nargs="*", help=f"scenes (default: all of {', '.join(SCENES)})")
    args = parser.parse_args(argv)
    status = 0
    for name in args.names or SCENES:
        result = run(name)
        if args.update:
            shutil.copyfile(os.path.join(result.out, "norms.tsv"), ref_path(name))
            print(f"updated {ref_path(name)}")
        else:
            failures = compare(os.path.join(result.out, "norms.tsv"), ref_path(name))
            print(f"{name}: {'ok' if not failures else 'DIFFERS'}")
            for line in failures:
                print("  " + line)
            status |= bool(failures)
    return status


if __name__ == "__main__":
    sys.exit(main())
