"""castopt.ocp."""
