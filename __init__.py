"""colorglove: real-time 26-DOF hand tracking from one camera with a colour glove.

The repository root is this package (``pyproject.toml`` maps it to ``colorglove``), so
the folders a reader sees are the import namespace's rooms, and arrows point down only:

- ``colorglove.runtime``: what live tracking needs (numpy, OpenCV, h5py, numba);
  imports nothing else of ours.
- ``colorglove.pipeline``: the offline stages that build a database (pyrender,
  scikit-learn, ...) and the benchmark's sections; imports ``runtime``.
- ``colorglove.apps``: what consumes a tracked hand (finger spelling, the demo); imports
  ``runtime`` and, for an app's own build stage, ``pipeline``.
- ``colorglove.cli``: the ``colorglove`` command, which composes all three.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("colorglove")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+source"
