"""Hamilton-Jacobi reachability: value tables (offline, JAX) and filters that read them (numpy)."""
