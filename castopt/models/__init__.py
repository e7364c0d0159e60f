"""castopt.models."""
