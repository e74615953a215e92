"""The studies behind ``docs/``: the actuators (``docs/actuators.md``), the gains at an embedded rate
(``docs/embedded-rate.md``), contact that can be lost (``docs/contact-loss.md``), the complete AIDC
(``docs/full-aidc.md``) and the NMPC (``docs/nmpc.md``); :mod:`.batch` is the command line of those
made of a batch of runs.

Layer: part of experiments; it may import every layer but the CLI.
"""
