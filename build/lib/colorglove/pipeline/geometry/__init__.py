"""Geometry of the hand model: the mesh and distances over its surface."""
