"""gyroalign tooling: the monolithic reference chain, the co-simulation master,
batch runs, results, plots and the CLI. The model cores are in
``gyroalign_components`` (the repository's ``gyroalign_components/`` folder)."""
