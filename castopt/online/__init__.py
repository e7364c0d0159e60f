"""castopt.online."""
