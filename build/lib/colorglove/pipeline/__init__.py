"""colorglove pipeline: the offline stages that build the database (may use pyrender, scikit-learn)."""
