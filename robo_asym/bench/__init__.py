"""Benchmarks (not tests): they print a table and write JSON."""
