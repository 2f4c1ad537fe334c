"""MediaPipe's ``solutions`` path on the glove: ``from colorglove.solutions import hands``.

One small folder so that MediaPipe code changes only its import (``mediapipe.solutions.hands``
-> ``colorglove.solutions.hands``); the code lives in ``colorglove.apps.sdk``.
"""
