"""Point-cloud and mesh file formats, one module per format.

Every reader returns ``(xyz, fields)``: an (N, 3) float64 array in the file's own units and a dict of
the other per-point fields (name -> (N,) array).  Readers raise :class:`~bridgetwin_core.errors.InputError`
for anything they cannot read, naming the file and, where it applies, the line or field.
"""
