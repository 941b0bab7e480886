"""Fitting a speaker: scan IO, fit targets, the parameter fit, fit plots and the speaker file."""
