"""Figures of runs (matplotlib, imported on use): the passive robot, motion control, the valve.

Layer: part of experiments; it may import every layer but the CLI.
"""
