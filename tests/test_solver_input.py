"""Bad input to a scene stops the run before any output, with a message naming the problem.

Each case runs tests/scenes/square.edp on a small mesh the test writes, with one thing wrong,
and asserts: exit status 2, a one-line "error: ..." naming the offending parameter, file or
label, and no output folder.
"""
import os

import numpy as np
import pytest

from tools.ffrun import run_scene
from tests.meshes import square_mesh, square_mesh_file, write_freefem_array

SCENE = "tests/scenes/square.edp"


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    return square_mesh_file(tmp_path_factory, 4)


def refused(*args, defines=None, message):
    run = run_scene(SCENE, *args, defines=defines, check=False)
    assert run.returncode == 2, f"exit status {run.returncode}\n{run.stdout[-2000:]}\n{run.stderr[-2000:]}"
    errors = [l for l in run.stderr.splitlines() if l.startswith("error: ")]
    assert errors, f"no 'error:' line on stderr:\n{run.stderr}"
    assert message in errors[0], f"{errors[0]!r} does not mention {message!r}"
    assert not os.path.exists(run.out), "a refused run must not create its output folder"
    return errors[0]


def test_a_valid_run_passes(mesh_file):
    run = run_scene(SCENE, "-mesh", mesh_file)
    assert run.returncode == 0 and os.path.exists(os.path.join(run.out, "norms.tsv"))
    # the set-up puts OpenBLAS behind the direct solvers, and the run checks it
    assert "BLAS               OpenBLAS" in run.file("summary.txt")


@pytest.mark.parametrize("args,message", [
    (("-KIbarr", "1e-7"), "unknown parameter '-KIbarr'"),
    (("-KIbar", "fast"), "-KIbar expects a number, got 'fast'"),
    (("-newtonMaxIts", "2.5"), "-newtonMaxIts expects an integer"),
    (("-nI0", "0.3"), "nS0 + nI0 + nB0 must be 1"),
    (("-KIbar", "-1e-7"), "-KIbar must be positive"),
    (("-kappa", "-1"), "-kappa must be >= 0"),
    (("-drugD", "1e-3"), "-drugD = 0.001 m^2/s is outside the plausible range"),
    (("-Dbar", "1e-11"), "unknown parameter '-Dbar'"),
    (("-snapshots", "1800,900"), "-snapshots must increase"),
    (("-snapshots", "7200"), "-snapshots: 7200 is outside (0, tEnd]"),
    (("-dtControl", "smart"), "-dtControl must be 'adaptive' or 'fixed'"),
    (("-timeErrorNorm", "rms"), "-timeErrorNorm must be 'max' or 'l2', got 'rms'"),
    (("-dt0", "10", "-dtMin", "100"), "-dtMin <= -dt0 <= -dtMax"),
    (("-pIFixed", "ventricle:0"), "unknown boundary label 'ventricle'"),
    (("-pIFixed", "7:0"), "label 7 (7) is not a boundary label of the mesh"),
    (("-pIFixed", "top"), "label top needs a value"),
    (("-pIFixed", "top:slow"), "'slow' is neither a number nor a numeric parameter"),
    (("-pIFlux", "top:-1e-7"), "-pIFixed and -pIFlux both name label 3"),
    (("-uFixed", "top"), "the scene has a rigid skeleton"),
    (("-pBFixed", "top:0"), "the scene has no blood phase"),
])
def test_invalid_parameters_are_refused(mesh_file, args, message):
    refused("-mesh", mesh_file, *args, message=message)


def test_a_missing_value_is_refused(mesh_file):
    refused("-mesh", mesh_file, "-KIbar", message="parameter -KIbar has no value")


def test_a_missing_mesh_is_refused():
    refused("-mesh", "no/such/file.mesh", message="no/such/file.mesh: mesh file not found")


def test_a_mesh_of_unknown_format_is_refused(tmp_path):
    path = tmp_path / "square.stl"
    path.write_text("solid\n")
    refused("-mesh", str(path), message="unknown mesh format")


def _tensor_field(nv, value):
    return np.tile(np.asarray(value, float), (nv, 1))


@pytest.mark.parametrize("case,message", [
    ("short", "tensor field A has 74 values, the mesh needs 75"),
    ("nan", "tensor field A: a value is not a number"),
    ("not-spd", "is not positive definite"),
])
def test_bad_tensor_files_are_refused(mesh_file, tmp_path, case, message):
    verts, _, _ = square_mesh(4)
    field = _tensor_field(len(verts), [1.5, 0.2, 1.5])
    values = field.ravel()
    if case == "short":
        values = values[:-1]
    elif case == "nan":
        values[7] = np.nan
    elif case == "not-spd":
        values[3:6] = [1.0, 2.0, 1.0]    # xy^2 > xx yy at vertex 1
    path = tmp_path / "A.txt"
    write_freefem_array(str(path), values)
    refused("-mesh", mesh_file, "-tensors", str(path), defines={"withAnisotropy": 1}, message=message)


def test_a_missing_tensor_file_is_refused(mesh_file):
    refused("-mesh", mesh_file, "-tensors", "no/A.txt", defines={"withAnisotropy": 1},
            message="no/A.txt: tensor field A file not found")


def test_a_vascular_marker_outside_0_1_is_refused(mesh_file, tmp_path):
    verts, _, _ = square_mesh(4)
    values = np.zeros(len(verts)); values[3] = 1.5
    path = tmp_path / "vascular.txt"
    write_freefem_array(str(path), values)
    refused("-mesh", mesh_file, "-vascular", str(path), defines={"withBlood": 1},
            message="vascular marker outside [0, 1]")


def test_a_good_tensor_file_is_used(mesh_file, tmp_path):
    verts, _, _ = square_mesh(4)
    path = tmp_path / "A.txt"
    write_freefem_array(str(path), _tensor_field(len(verts), [1.5, 0.2, 1.5]))
    run = run_scene(SCENE, "-mesh", mesh_file, "-tensors", str(path), defines={"withAnisotropy": 1})
    assert "anisotropy" in run.file("summary.txt")
