"""Sweeps that regenerate the paper's tables and figures: ``python -m experiments --help``."""
