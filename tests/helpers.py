"""Independent references used by the tests: quadrature and Monte Carlo, written here
and sharing no code with the package beyond the data types."""
