"""fuzzy_ekf model core."""
