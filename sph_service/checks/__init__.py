"""Checks against analytic references: the hydrostatic column."""
