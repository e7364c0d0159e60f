"""One table problem adapter per module (registered in :data:`castopt.lut.adapters.ADAPTERS`)."""
