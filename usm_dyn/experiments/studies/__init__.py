"""The studies behind ``docs/``: the actuators (``docs/actuators.md``), the complete AIDC (``docs/full-aidc.md``).

Layer: part of experiments; it may import every layer but the CLI.
"""
