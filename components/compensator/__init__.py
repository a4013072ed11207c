"""compensator model core."""
