"""Experiment runner of the servo-emulation toolkit: runs, records and analyses experiments."""
