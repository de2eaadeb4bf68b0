"""Old name of :mod:`.design_numerics`: ``import pantograph_control.linear_design`` keeps working.

This module is :mod:`.design_numerics` itself (the same module object), not a copy of its names.
"""
import sys

from . import design_numerics

sys.modules[__name__] = design_numerics
