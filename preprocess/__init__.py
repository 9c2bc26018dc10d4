"""Python preprocessing of the CED simulator: DTI volumes, tissue tensors, meshes, fields.

One module per format or step:
nrrd.py and nifti.py read and write volumes; dti.py turns them into world-frame diffusion
tensors; calibrate.py makes the dimensionless tissue tensors A of docs/model.md (paper eq. 15-16);
phantom.py writes a synthetic brain in teem's format; plots_dti.py draws it.
Run them from the repository root as ``python -m preprocess.<module>``.
"""
