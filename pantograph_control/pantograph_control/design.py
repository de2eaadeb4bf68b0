"""Old name of :mod:`.joint_designs`: ``import pantograph_control.design`` keeps working.

This module is :mod:`.joint_designs` itself (the same module object), not a copy of its names.
"""
import sys

from . import joint_designs

sys.modules[__name__] = joint_designs
