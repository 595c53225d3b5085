"""Specs for robots this package did not write: the model, the cover and the rows from MuJoCo."""
