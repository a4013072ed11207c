"""Pieces every model core shares: port declarations, parameter checks, rotations."""
