"""The thesis's procedures and chapter-4 report: alignment, calibration runs, figures, claims."""
