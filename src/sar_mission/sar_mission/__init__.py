"""Scripted mission harness: starts every node in its own process from a parameters YAML, runs a scenario to its end condition, records it and writes the report."""
