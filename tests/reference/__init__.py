"""Literal reference implementations of the GT and metric rules, for tests to compare against."""
