"""gyroalign model cores: plain Python + numpy, no FMI.

Installed as ``gyroalign_components``; copied into each FMU under a name unique
to that FMU (``gyroalign_components_<name>``), so nothing here may import anything but
numpy, the standard library and this package (relative imports only).
"""
