# mk/mesh.mk: brain meshes (gmsh .msh -> medit .mesh) and the per-vertex DTI fields the solver
# reads, for the default scenes; their pictures. Included by the top Makefile; uses PYTHON and
# SETUP_STAMP from there. Parameters of each mesh: scenarios/geometry/<name>.json.

MESH_DIR     := build/mesh
FIELD_DIR    := build/fields
MESH_FIG_DIR := build/figures/mesh
MESH_NAMES   := brain-slice brain-slice-coarse hemisphere hemisphere-coarse
# the phantom of mk/dti.mk: tensors, tissue labels (preprocess/labels.py), vessels
MESH_DTI     := build/dti/phantom-dti.nhdr
MESH_LABELS  := build/dti/phantom-labels.nrrd
MESH_VESSELS := build/dti/phantom-vessels.nrrd

MSH_FILES    := $(MESH_NAMES:%=$(MESH_DIR)/%.msh)
MESH_FILES   := $(MESH_NAMES:%=$(MESH_DIR)/%.mesh)
FIELD_FILES  := $(foreach n,$(MESH_NAMES),$(addprefix $(FIELD_DIR)/$(n)-,A.txt vascular.txt fa.txt))
MESH_FIGURES := $(foreach n,$(MESH_NAMES),$(addprefix $(MESH_FIG_DIR)/$(n)-,mesh.png fields.png))
# the Python a mesh is made of, and what checks it (preprocess/meshcheck.py)
MESH_CHECK_PY := $(addprefix preprocess/,meshcheck.py labels.py mask.py atomic.py)
GEOMETRY_PY  := $(addprefix preprocess/,geometry.py slice_mesh.py hemisphere_mesh.py meshing.py \
                  contours.py surfaces.py convert.py nifti.py) $(NRRD_PY) $(MESH_CHECK_PY)


## meshes      : default meshes + fields -> build/mesh/<name>.{msh,mesh}, build/fields/<name>-{A,vascular,fa}.txt
.PHONY: meshes figures-mesh
meshes: $(MSH_FILES) $(MESH_FILES) $(FIELD_FILES)

$(MESH_DIR)/%.msh: scenarios/geometry/%.json $(GEOMETRY_PY) $(MESH_LABELS) | $(SETUP_STAMP)
	$(PYTHON) -m preprocess.geometry $< $(MESH_LABELS) $@

# convert refuses a mesh FreeFEM would stop on or that is not in metres (also a user's own
# build/mesh/<name>.msh), so no scene is run on it
$(MESH_DIR)/%.mesh: $(MESH_DIR)/%.msh preprocess/convert.py $(MESH_CHECK_PY) | $(SETUP_STAMP)
	$(PYTHON) -m preprocess.convert $< $@

# one run writes the three field files of a mesh (grouped target)
$(FIELD_DIR)/%-A.txt $(FIELD_DIR)/%-vascular.txt $(FIELD_DIR)/%-fa.txt &: $(MESH_DIR)/%.mesh scenarios/geometry/%.json \
    $(MESH_DTI) $(MESH_LABELS) $(MESH_VESSELS) preprocess/fields.py $(DTI_PY) | $(SETUP_STAMP)
	$(PYTHON) -m preprocess.fields $(MESH_DTI) $< $(FIELD_DIR)/$* --geometry scenarios/geometry/$*.json \
	  --labels $(MESH_LABELS) --vessels $(MESH_VESSELS) --diffusivity-unit $(DTI_UNIT)

## figures-mesh: mesh and field pictures -> build/figures/mesh/<name>-{mesh,fields}.png
figures-mesh: $(MESH_FIGURES)

$(MESH_FIG_DIR)/%-mesh.png: $(MESH_DIR)/%.mesh preprocess/plots_mesh.py | $(SETUP_STAMP)
	MPLBACKEND=Agg $(PYTHON) -m preprocess.plots_mesh $< $@

$(MESH_FIG_DIR)/%-fields.png: $(MESH_DIR)/%.mesh $(FIELD_DIR)/%-A.txt $(FIELD_DIR)/%-vascular.txt $(FIELD_DIR)/%-fa.txt \
    preprocess/plots_mesh.py | $(SETUP_STAMP)
	MPLBACKEND=Agg $(PYTHON) -m preprocess.plots_mesh $< $@ --fields $(FIELD_DIR)/$*
