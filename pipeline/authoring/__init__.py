"""Pose content authored by the project: ASL letters, gestures, jiggle, motions."""
