"""Benchmarks of gbe-filters; ``python -m benchmarks`` runs them all (see __main__)."""
