"""Building the FMUs (cores + pythonfmu slave + the C shim) and the SSP archives."""
