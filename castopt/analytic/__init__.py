"""castopt.analytic."""
