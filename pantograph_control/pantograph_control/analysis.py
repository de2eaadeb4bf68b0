"""Old name of :mod:`.loop_analysis`: ``import pantograph_control.analysis`` keeps working.

This module is :mod:`.loop_analysis` itself (the same module object), not a copy of its names.
"""
import sys

from . import loop_analysis

sys.modules[__name__] = loop_analysis
