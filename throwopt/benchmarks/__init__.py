"""Benchmarks behind ``throwopt bench``: each writes its figures as JSON."""
