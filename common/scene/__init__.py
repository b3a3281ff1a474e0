"""Scenes of brick instances: assemblies, connections, collision, edit operations and LDraw I/O."""
