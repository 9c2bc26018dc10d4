# mk/dti.mk: the synthetic DTI phantom (teem NRRD) and its Fig. 3-like pictures.
# Included by the top Makefile; uses PYTHON and SETUP_STAMP from there.

DTI_DIR      := build/dti
DTI_FIG_DIR  := build/figures/dti
PHANTOM      := $(addprefix $(DTI_DIR)/,phantom-dti.nhdr phantom-dti.raw.gz phantom-labels.nrrd phantom-vessels.nrrd)
DTI_FIGURES  := $(addprefix $(DTI_FIG_DIR)/,glyphs.png dec-fa.png dd-components.png vessels.png)
# the axial slice and catheter of the phantom [m]; tests/test_phantom.py checks that these
# equal preprocess.phantom.DEFAULT_SLICE_Z_M and DEFAULT_CATHETER_XY_M
PHANTOM_SLICE_Z    := 0.016
PHANTOM_CATHETER_XY := 0.032 -0.004
# unit of the stored diffusivities, for every step that reads the tensors (fields, figures):
# auto (picked by the brain range of MD), m2/s, mm2/s, um2/ms (= 1e-3 mm2/s) or um2/s;
# e.g. make meshes DTI_UNIT=um2/ms
DTI_UNIT ?= auto
# the Python that reads and analyses tensor volumes (a change rebuilds what depends on it)
NRRD_PY := $(addprefix preprocess/,nrrd.py nrrd_vocabulary.py nrrd_header.py nrrd_payload.py \
             nrrd_geometry.py compressed.py atomic.py)
DTI_PY := $(addprefix preprocess/,dti.py tensors.py tensor_volume.py calibrate.py nifti.py) $(NRRD_PY)


## phantom     : synthetic brain DTI phantom -> build/dti/phantom-{dti.nhdr,dti.raw.gz,labels.nrrd,vessels.nrrd}
.PHONY: phantom figures-dti
phantom: $(PHANTOM)

# one run writes all four files (grouped target)
$(PHANTOM) &: preprocess/phantom.py preprocess/labels.py $(NRRD_PY) | $(SETUP_STAMP)
	$(PYTHON) -m preprocess.phantom $(DTI_DIR)

## figures-dti : phantom pictures (glyphs, direction-coloured FA, DD components, vessels) -> build/figures/dti/
figures-dti: $(DTI_FIGURES)

$(DTI_FIGURES) &: preprocess/plots_dti.py $(DTI_PY) $(PHANTOM) | $(SETUP_STAMP)
	MPLBACKEND=Agg $(PYTHON) -m preprocess.plots_dti $(DTI_DIR)/phantom-dti.nhdr \
	  --labels $(DTI_DIR)/phantom-labels.nrrd --vessels $(DTI_DIR)/phantom-vessels.nrrd \
	  --slice-z $(PHANTOM_SLICE_Z) --catheter $(PHANTOM_CATHETER_XY) --out $(DTI_FIG_DIR) \
	  --diffusivity-unit $(DTI_UNIT)
