"""One module per ``castopt`` command; see :mod:`castopt.cli`."""
