"""Lookup tables of solutions over grids (schema, build, read/query); see docs/lut-format.md.

>>> from castopt.lut import LookupTable, build_table, load_spec
>>> build_table(load_spec("one_cable"), "lut/one_cable.h5", workers=2)
>>> LookupTable.load("lut/one_cable.h5").query([0.7, -0.3])["tf"]
"""

from castopt.lut.build import build_table
from castopt.lut.spec import BuildSpec, load_spec
from castopt.lut.table import LookupTable, QueryStatus, TableEntry, check_table

__all__ = ["BuildSpec", "LookupTable", "QueryStatus", "TableEntry", "build_table",
           "check_table", "load_spec"]
