"""colorglove runtime: everything live tracking needs (numpy, OpenCV, h5py, faiss only)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("colorglove")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+source"
