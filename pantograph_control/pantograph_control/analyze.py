"""Old name of :mod:`.bag_analysis`: ``import pantograph_control.analyze`` keeps working.

This module is :mod:`.bag_analysis` itself (the same module object), not a copy of its names.
"""
import sys

from . import bag_analysis

if __name__ == "__main__":  # python -m pantograph_control.analyze
    sys.exit(bag_analysis.main())
sys.modules[__name__] = bag_analysis
