"""Skills: planners and estimators in plain Python and numpy; they import neither py_trees nor zenoh."""
