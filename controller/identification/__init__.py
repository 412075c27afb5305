"""Identification: fit the model's parameters to measured records (output-error least squares)."""
from .fit import FitResult, Record, fit, load_record, step_sequence

__all__ = ["FitResult", "Record", "fit", "load_record", "step_sequence"]
