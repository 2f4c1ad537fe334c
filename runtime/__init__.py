"""colorglove runtime: everything live tracking needs (numpy, OpenCV, h5py, faiss, numba only)."""
