"""platform model core."""
