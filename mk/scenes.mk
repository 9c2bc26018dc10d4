# mk/scenes.mk: the paper's CED scenes (Ehlers & Wagner 2012), their figures and clinical
# summaries. Included by the top Makefile (FF_RUN, FF_SRC, PLUGIN, PYTHON, SETUP_STAMP).
# A run's folder is complete when its .done stamp exists; a failed run keeps its snapshots.

SCENE_DEPS := $(FF_SRC) $(PLUGIN) $(if $(filter-out 1,$(NP)),$(MPI_SHIM))
POST_SRC   := postprocess/results.py
SLICE      := results/brain-slice-2d
SLICE_ISO  := results/brain-slice-2d-isotropic
# the hemisphere mesh: hemisphere (default) or hemisphere-coarse (make hemisphere HEMI_GEOMETRY=hemisphere-coarse)
HEMI_GEOMETRY ?= hemisphere
HEMI       ?= results/$(HEMI_GEOMETRY)-3d
# HEMI_ARGS: more scene options for the hemisphere run, e.g. HEMI_ARGS="-checkpointInterval 0"
# (a checkpoint after every step, for a long run that may be stopped at any time)
HEMI_ARGS  ?=
# RESUME=1: a run whose folder holds a checkpoint (killed, or stopped for the day) continues
# from it instead of starting again (the same scene and arguments are the user's to keep)
RESUME_ARGS = $(if $(filter 1,$(RESUME)),$(if $(wildcard $(@D)/checkpoint.txt),-restart 1))
# the slice mesh of the Fig. 7 study: brain-slice, or STUDY_KI_GEOMETRY=brain-slice-coarse (its own folder)
STUDY_KI_GEOMETRY ?= brain-slice
STUDY_KI   := results/study-KI$(if $(filter-out brain-slice,$(STUDY_KI_GEOMETRY)),-$(STUDY_KI_GEOMETRY))
KI_VALUES  := 1e-7 1e-8 1e-9
.PRECIOUS: results/%/.done

$(SLICE)/.done: scenarios/brain-slice-2d.edp build/mesh/brain-slice.mesh build/fields/brain-slice-A.txt $(SCENE_DEPS)
	$(FF_RUN) $< -out $(@D) $(RESUME_ARGS)
	@touch $@

$(SLICE_ISO)/.done: scenarios/brain-slice-2d.edp build/mesh/brain-slice.mesh $(SCENE_DEPS)
	$(FF_RUN) $< -DwithAnisotropy=0 -out $(@D) $(RESUME_ARGS)
	@touch $@

$(HEMI)/.done: scenarios/hemisphere-3d.edp build/mesh/$(HEMI_GEOMETRY).mesh build/fields/$(HEMI_GEOMETRY)-A.txt $(SCENE_DEPS)
	$(FF_RUN_NP) $< -geometry $(HEMI_GEOMETRY) $(HEMI_ARGS) -out $(@D) $(RESUME_ARGS)
	@touch $@

# Fig. 7 of the paper: 48 h at three interstitial permeabilities, with the ventricle wall free
# to move (the scene's default) and held (-uFixed cortex,ventricle): the paper does not state
# the ventricle's mechanical condition, and the displacement depends on it
COMMA := ,
STUDY_KI_MESH = build/mesh/$(STUDY_KI_GEOMETRY).mesh build/fields/$(STUDY_KI_GEOMETRY)-A.txt
STUDY_KI_RUN = $(FF_RUN) $< -geometry $(STUDY_KI_GEOMETRY) -KIbar $(1) -tEnd 172800 -snapshots 7200,43200,86400 $(2) -out $(@D) $(RESUME_ARGS)
$(STUDY_KI)/held-%/.done: scenarios/brain-slice-2d.edp $(STUDY_KI_MESH) $(SCENE_DEPS)
	$(call STUDY_KI_RUN,$*,-uFixed cortex$(COMMA)ventricle)
	@touch $@
$(STUDY_KI)/%/.done: scenarios/brain-slice-2d.edp $(STUDY_KI_MESH) $(SCENE_DEPS)
	$(call STUDY_KI_RUN,$*,)
	@touch $@

# What the remaining pressure gap at KI = 1e-9 depends on: the coarse slice, ventricle held,
# 48 h, at several kappa (catheter radius 0.5 mm) and catheter radii (kappa 1.4, the same
# vbarI; meshes of scenarios/geometry/brain-slice-coarse-r<radius>mm.json). A run that gives
# up is a result too: its summary.txt status goes into the report.
STUDY_KI_SENS := results/study-KI-sensitivity
SENS_KAPPAS   := 0 0.35 0.7 1.4 2.8
SENS_RADII_MM := 0.35 0.6 0.7
SENS_RUNS     := $(SENS_KAPPAS:%=$(STUDY_KI_SENS)/kappa-%) $(SENS_RADII_MM:%=$(STUDY_KI_SENS)/radius-%mm)
# (the summary.txt of an earlier run is removed first: only this run's own may stand for it)
SENS_RUN = rm -f $(@D)/summary.txt; $(FF_RUN) $< -geometry $(1) -KIbar 1e-9 -uFixed cortex$(COMMA)ventricle -tEnd 172800 -snapshots 86400 $(2) \
  -out $(@D) $(RESUME_ARGS) || test -f $(@D)/summary.txt
$(STUDY_KI_SENS)/kappa-%/.done: scenarios/brain-slice-2d.edp build/mesh/brain-slice-coarse.mesh build/fields/brain-slice-coarse-A.txt $(SCENE_DEPS)
	$(call SENS_RUN,brain-slice-coarse,-kappa $*)
	@touch $@
$(STUDY_KI_SENS)/radius-%mm/.done: scenarios/brain-slice-2d.edp build/mesh/brain-slice-coarse-r%mm.mesh build/fields/brain-slice-coarse-r%mm-A.txt $(SCENE_DEPS)
	$(call SENS_RUN,brain-slice-coarse-r$*mm,)
	@touch $@

# figures and summaries of a run folder
results/%/fig5-concentration.png: results/%/.done postprocess/figures.py $(POST_SRC) | $(SETUP_STAMP)
	$(PYTHON) -m postprocess.figures concentration $(<D) $@
results/%/fig6-fields.png: results/%/.done postprocess/figures.py $(POST_SRC) | $(SETUP_STAMP)
	$(PYTHON) -m postprocess.figures fields $(<D) $@
results/%/clinical.csv results/%/clinical.png &: results/%/.done postprocess/clinical.py $(POST_SRC) | $(SETUP_STAMP)
	$(PYTHON) -m postprocess.clinical $(<D) $(<D)/clinical.csv --plot $(<D)/clinical.png

$(SLICE)/anisotropy.png: $(SLICE)/.done $(SLICE_ISO)/.done postprocess/figures.py $(POST_SRC) | $(SETUP_STAMP)
	$(PYTHON) -m postprocess.figures compare $(SLICE) $(SLICE_ISO) $@ --labels DTI isotropic
$(STUDY_KI)/fig7-permeability.png: $(KI_VALUES:%=$(STUDY_KI)/%/.done) $(KI_VALUES:%=$(STUDY_KI)/held-%/.done) postprocess/figures.py $(POST_SRC) | $(SETUP_STAMP)
	$(PYTHON) -m postprocess.figures study $@ $(KI_VALUES:%=$(STUDY_KI)/%) $(KI_VALUES:%=$(STUDY_KI)/held-%) \
	  --labels $(KI_VALUES:%=KI=%m/s,ventricle-free) $(KI_VALUES:%=KI=%m/s,ventricle-held) --paper

SLICE_OUT := $(addprefix $(SLICE)/,fig5-concentration.png fig6-fields.png clinical.csv clinical.png)
HEMI_OUT  := $(addprefix $(HEMI)/,fig5-concentration.png fig6-fields.png clinical.csv clinical.png)

# the result reports of docs/results/, generated from the run's own files
REPORT_SRC := postprocess/report.py $(POST_SRC)
docs/results/slice.md: $(SLICE)/clinical.csv $(REPORT_SRC) | $(SETUP_STAMP)
	$(PYTHON) -m postprocess.report run $(SLICE) $@ --made-by "make slice" --title "The 2-D brain slice, 3 days of infusion"
STUDY_KI_MADE_BY := make study-KI$(if $(filter-out brain-slice,$(STUDY_KI_GEOMETRY)), STUDY_KI_GEOMETRY=$(STUDY_KI_GEOMETRY))
docs/results/fig7.md: $(KI_VALUES:%=$(STUDY_KI)/%/.done) $(KI_VALUES:%=$(STUDY_KI)/held-%/.done) $(SENS_RUNS:%=%/.done) \
    $(REPORT_SRC) postprocess/figures.py | $(SETUP_STAMP)
	$(PYTHON) -m postprocess.report study-ki $@ --made-by "$(STUDY_KI_MADE_BY)" \
	  --runs $(KI_VALUES:%=$(STUDY_KI)/%) $(KI_VALUES:%=$(STUDY_KI)/held-%) --sensitivity $(SENS_RUNS)
docs/results/hemisphere.md: $(HEMI)/clinical.csv $(REPORT_SRC) | $(SETUP_STAMP)
	$(PYTHON) -m postprocess.report run $(HEMI) $@ --made-by "make hemisphere" \
	  --title "The 3-D hemisphere ($(HEMI_GEOMETRY)), 3 days of infusion"

## slice       : the 2-D brain slice, 3 days of infusion -> results/brain-slice-2d/ (figures, clinical.csv), docs/results/slice.md
## slice-anisotropy: the slice with isotropic tissue too, and the comparison -> results/brain-slice-2d/anisotropy.png
## study-KI    : Fig. 7, 48 h at KI = 1e-7, 1e-8, 1e-9 m/s, ventricle wall free and held, and the sensitivity below -> results/study-KI/fig7-permeability.png, docs/results/fig7.md; STUDY_KI_GEOMETRY=brain-slice-coarse for the coarse slice (-> results/study-KI-brain-slice-coarse/)
## study-KI-sensitivity: the pressure gap at KI = 1e-9 (coarse slice, ventricle held, 48 h) against kappa and the catheter radius -> results/study-KI-sensitivity/
## hemisphere  : the 3-D hemisphere, 3 days -> results/hemisphere-3d/ (figures, clinical.csv), docs/results/hemisphere.md; HEMI_GEOMETRY=hemisphere-coarse for the coarse mesh, NP=4 for 4 MPI ranks, RESUME=1 to continue a stopped run from its checkpoint, HEMI_ARGS="..." for more scene options
## paper       : all of the above
.PHONY: slice slice-anisotropy study-KI study-KI-sensitivity hemisphere paper
slice: $(SLICE_OUT) docs/results/slice.md
slice-anisotropy: $(SLICE)/anisotropy.png
study-KI: $(STUDY_KI)/fig7-permeability.png docs/results/fig7.md
study-KI-sensitivity: $(SENS_RUNS:%=%/.done)
hemisphere: $(HEMI_OUT) docs/results/hemisphere.md
paper: slice slice-anisotropy study-KI hemisphere

## run-mesh    : a mesh of your own: make run-mesh MESH=my.msh ARGS="-pIFlux catheter:vbarI -pIFixed cortex:0 -out results/my" (scenarios/mesh.edp; the dimension and the label names come from the file, examples in the scene's header; MESH_EXTENT="MIN MAX" [m] for a mesh that is not brain-sized)
.PHONY: run-mesh
run-mesh: $(PLUGIN) | $(SETUP_STAMP)
	@test -n "$(MESH)" || { echo "error: give MESH=<file>.msh or .mesh (and ARGS=...)" >&2; exit 2; }
	FREEFEM="$(FREEFEM)" $(PYTHON) scenarios/mesh.py $(if $(MESH_EXTENT),--brain-extent $(MESH_EXTENT)) $(MESH) $(ARGS)

## run         : any scene: make run SCENE=scenarios/x.edp ARGS="-KIbar 1e-8 -out results/x" [NP=2]
.PHONY: run
run: $(PLUGIN) $(if $(filter-out 1,$(NP)),$(MPI_SHIM)) | $(SETUP_STAMP)
	@test -n "$(SCENE)" || { echo "error: give SCENE=scenarios/<scene>.edp (and ARGS=...)" >&2; exit 2; }
	$(FF_RUN_NP) $(SCENE) $(ARGS)
