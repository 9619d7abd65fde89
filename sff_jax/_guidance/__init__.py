"""Closed-loop guidance under navigation, actuation and model errors (docs/guidance.md)."""
