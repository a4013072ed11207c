"""motion_profile model core."""
