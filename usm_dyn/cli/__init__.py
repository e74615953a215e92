"""The ``usm`` command line: :func:`main`.

Layer: the top; it may import every other layer, and nothing imports it.
"""

from usm_dyn.cli.commands import main

__all__ = ["main"]
