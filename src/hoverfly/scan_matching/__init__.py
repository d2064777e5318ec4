"""Laser scan matching after Olson: likelihood tables, exhaustive and multi-resolution search, covariance."""
