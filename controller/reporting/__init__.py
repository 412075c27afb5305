"""Reporting: result files (CSV, JSON, written atomically) and plots."""
