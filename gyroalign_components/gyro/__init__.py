"""gyro model core."""
