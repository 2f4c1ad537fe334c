"""Rendering: offscreen OpenGL contexts and renderers, camera effects, pictures."""
