"""castopt.lut."""
