"""castopt.sim."""
