"""Applications: consumers of a tracked hand through the runtime's public API."""
