"""Geometry every domain shares: rotations as the bus carries them (unit quaternions w, x, y, z)."""
