"""``mediapipe.solutions.hands`` on the colour glove: see ``colorglove.apps.sdk.hands``."""

from colorglove.apps.sdk.hands import (  # noqa: F401
    HAND_CONNECTIONS,
    HAND_PALM_CONNECTIONS,
    Classification,
    ClassificationList,
    HandLandmark,
    Hands,
    HandsResult,
    Landmark,
    LandmarkList,
    NormalizedLandmark,
    NormalizedLandmarkList,
)

__all__ = ["HAND_CONNECTIONS", "HAND_PALM_CONNECTIONS", "Classification", "ClassificationList", "HandLandmark", "Hands", "HandsResult",
           "Landmark", "LandmarkList", "NormalizedLandmark", "NormalizedLandmarkList"]
