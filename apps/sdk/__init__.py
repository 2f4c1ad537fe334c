"""The software kit for others' applications: a MediaPipe-compatible hands API, exporters, streams
(VMC, WebSocket), the live window and the browser viewer.

``colorglove.solutions.hands`` re-exports ``colorglove.apps.sdk.hands`` under MediaPipe's path
(``mediapipe.solutions.hands``), so code written for MediaPipe Hands changes only its import.
"""
