"""One label table (preprocess/labels.py): FreeFEM's names of the boundaries agree with it,
the meshes geometry.py writes carry it, and the phantom's tissue classes are its own."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from preprocess import labels

ROOT = Path(__file__).resolve().parents[1]
FREEFEM_SOURCES = sorted([*ROOT.glob("freefem/**/*.idp"), *ROOT.glob("scenarios/**/*.edp"),
                          *ROOT.glob("scenarios/**/*.idp")])
# a -labelNames value given to a scene, or the default of a paramString/sceneString (a
# placeholder such as "name=number" in a usage comment is not a value)
LABEL_LIST = r"\w+=\d+(?:,\w+=\d+)*"
LABEL_NAMES = re.compile(rf'-labelNames\s+({LABEL_LIST})\b|"-?labelNames",\s*"({LABEL_LIST})"')
BOUNDARY_USE = re.compile(r"-(?:pIFlux|pIFixed|pBFlux|cFixed|cFlux|uFixed|uxFixed|traction)\s+([^\s\"]+)")


def parse_label_names(text: str) -> dict:
    return {name: int(number) for name, number in (item.split("=") for item in text.split(","))}


def test_freefem_default_label_names_are_the_table():
    params = (ROOT / "freefem" / "run" / "params.idp").read_text()
    m = re.search(r'paramString\("-labelNames",\s*"([^"]*)"', params)
    assert m, "freefem/run/params.idp has no -labelNames default"
    assert parse_label_names(m.group(1)) == {v: k for k, v in labels.BOUNDARY_NAMES.items()}
    assert m.group(1) == labels.freefem_label_names()


def test_scenes_give_the_table_names_the_table_numbers():
    """A scene may name its own boundaries (bottom, outer, cavity); a name of the table keeps
    the table's number wherever it is used."""
    table = {v: k for k, v in labels.BOUNDARY_NAMES.items()}
    seen = 0
    for path in FREEFEM_SOURCES:
        for m in LABEL_NAMES.finditer(path.read_text()):
            for name, number in parse_label_names(m.group(1) or m.group(2)).items():
                if name in table:
                    seen += 1
                    assert number == table[name], f"{path.relative_to(ROOT)}: {name}={number}, " \
                                                  f"preprocess/labels.py has {name}={table[name]}"
    assert seen >= 3                 # the default, and the ring scenes' catheter


def test_brain_scenes_use_only_names_of_the_table():
    """The brain scenes rely on the default names: every boundary they name is in the table."""
    for scene in ("brain-slice-2d.edp", "hemisphere-3d.edp"):
        text = (ROOT / "scenarios" / scene).read_text()
        assert not LABEL_NAMES.search(text)
        names = {item.split(":")[0] for m in BOUNDARY_USE.finditer(text) for item in m.group(1).split(",")}
        assert names and names <= set(labels.BOUNDARY_NAMES.values()), (scene, names)


def test_generated_slice_mesh_carries_the_table(tmp_path):
    """The physical groups of a generated mesh: the table's numbers under the table's names."""
    import gmsh

    from preprocess import geometry as g
    from preprocess import mask as mk
    from preprocess.meshing import gmsh_session
    from preprocess.slice_mesh import build_slice
    from tests.test_geometry import CATHETER_2D, synthetic_labels

    lab, aff = synthetic_labels(spacing=4e-3)
    out = tmp_path / "s.msh"
    opts = {k: v[0] for k, v in g.OPTIONS.items()}
    build_slice(mk.LabelVolume(lab, aff), out, {**opts, "z": 0.0, "catheter": CATHETER_2D,
                                                "h_catheter": 8e-4, "h_far": 1e-2, "grading": 0.5})
    with gmsh_session("read"):
        gmsh.open(str(out))
        groups = {gmsh.model.getPhysicalName(d, t): (d, t) for d, t in gmsh.model.getPhysicalGroups()}
    for number, name in labels.BOUNDARY_NAMES.items():
        if name != "midline":
            assert groups[name] == (1, number)
    assert groups["tissue"] == (2, labels.REGION_TISSUE)


def test_phantom_tissue_classes_are_the_table(tmp_path):
    """The phantom uses every class of the table, and its label file says which is which."""
    from preprocess import phantom

    ph = phantom.make_phantom(voxel_mm=5.0)
    assert set(np.unique(ph.labels).tolist()) == set(labels.TISSUE_NAMES)
    phantom.write_phantom(tmp_path, ph)
    header = (tmp_path / "phantom-labels.nrrd").read_bytes().split(b"\n\n")[0].decode()
    for number, name in labels.TISSUE_NAMES.items():
        assert f"{number} {name}" in header
