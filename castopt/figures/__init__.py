"""Paper figures: one module ``figNN`` per figure, each with ``make(overrides, quick) -> Figure``.

Figures only call the library; the CLI (``castopt figures``), ``castopt reproduce`` and the
notebooks all use these functions.
"""
