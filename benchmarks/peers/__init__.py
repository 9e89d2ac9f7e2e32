"""Peers: the same closed loops as the package runs, written the way a paper's author
would in plain Python, for ``benchmarks/`` to time and compare against. Not installed:
the package must not depend on them."""
