"""The co-simulation engine: SSP reading, the master's stepping, results; and the monolithic chain."""
