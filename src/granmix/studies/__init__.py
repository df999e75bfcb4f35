"""Numerical studies behind granmix's defaults (run as modules; each returns a Markdown table)."""
