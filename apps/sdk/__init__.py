"""The software kit around the tracker: streams, the live window, the browser viewer, the API."""
