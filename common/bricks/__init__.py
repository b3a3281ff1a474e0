"""Parametric LEGO brick catalog: meshes, collision boxes, polarised snaps, symmetry, LDraw ids, colours."""
