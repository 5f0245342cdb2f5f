"""Small services that need no simulator or robot: bring-up signals and stream health monitoring."""
