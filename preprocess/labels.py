"""The project's label numbers: the one definition for Python.

Two tables:

- Boundary labels of the solver meshes (gmsh physical groups of dimension d-1, medit refs
  of the boundary facets). FreeFEM names them by ``-labelNames``; its default in
  freefem/run/params.idp is ``freefem_label_names()`` (tests/test_labels.py checks that they
  agree, and that the scenes that name these boundaries give them these numbers).
- Tissue classes of label volumes (the phantom, a segmentation): what geometry.py meshes as
  tissue and as ventricle cavities, what plots_dti.py colours.

The region (element) label of every mesh preprocess/geometry.py writes is ``REGION_TISSUE``.
"""

from __future__ import annotations

# boundary labels of the meshes
CORTEX, VENTRICLE, CATHETER, MIDLINE = 1, 2, 3, 4
BOUNDARY_NAMES = {CORTEX: "cortex", VENTRICLE: "ventricle", CATHETER: "catheter", MIDLINE: "midline"}
REGION_TISSUE = 1
# boundaries a solver mesh needs: the outer tissue boundary and the catheter wall
REQUIRED_BOUNDARIES = (CORTEX, CATHETER)

# tissue classes of label volumes
BACKGROUND, GREY_MATTER, WHITE_MATTER, CSF = 0, 1, 2, 3
TISSUE_NAMES = {BACKGROUND: "background", GREY_MATTER: "grey matter", WHITE_MATTER: "white matter",
                CSF: "CSF"}
TISSUE = (GREY_MATTER, WHITE_MATTER)          # meshed as tissue
VENTRICLES = (CSF,)                           # holes (2-D) or cavities (3-D) of the tissue


def boundary_name(label: int) -> str:
    """Name of a boundary label, or '?' for a number outside the table."""
    return BOUNDARY_NAMES.get(int(label), "?")


def freefem_label_names() -> str:
    """The table as FreeFEM's -labelNames value: "cortex=1,ventricle=2,catheter=3,midline=4"."""
    return ",".join(f"{name}={number}" for number, name in sorted(BOUNDARY_NAMES.items()))
