"""What every pantograph package may depend on.

The report's constants (:mod:`.report`), the plant model (:mod:`.model`) and the pure closed-loop
core (:mod:`.loop`), and the C headers the compiled kernels of the other packages share
(:func:`get_include`). No ROS import.
"""
import os


def get_include() -> str:
    """Return the folder of the C headers shared by the compiled kernels.

    ``#include <pantograph_common/fast_pair.h>`` and ``<pantograph_common/kernel_type.h>``, as
    ``numpy.get_include()`` for numpy's.
    """
    return os.path.join(os.path.dirname(os.path.abspath(__file__)), "include")
