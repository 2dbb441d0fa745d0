"""Benchmarks behind `dhc bench`: each writes a JSON file of measured figures."""
