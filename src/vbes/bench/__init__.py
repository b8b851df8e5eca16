"""Benchmarks: each measures vbes against a baseline run side by side in the same process."""
