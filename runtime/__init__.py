"""colorglove runtime: everything live tracking needs (numpy, scipy, OpenCV, h5py, numba only; faiss only for the reference search)."""
