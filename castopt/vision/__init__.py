"""castopt.vision."""
