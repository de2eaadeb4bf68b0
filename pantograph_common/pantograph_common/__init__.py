"""What every pantograph package may depend on.

The report's constants (:mod:`.report`), the plant model (:mod:`.model`) and the pure closed-loop
core (:mod:`.loop`), and the C headers the compiled kernels of the other packages share
(:func:`get_include`): no ROS import in any of them.

The nodes' shared ROS plumbing, imported only by nodes: :mod:`.node_support` (one import for
all of it: :mod:`.node_qos` QoS profiles and names, :mod:`.node_spinning` executors and the spin
loop, diagnostics and logging helpers), :mod:`.loop_health` (does a node hold its rate),
:mod:`.parameter_schema` (parameters from one schema), :mod:`.realtime_scheduling`, and the
hand-written CDR codecs :mod:`.cdr`, :mod:`.loop_codec`, :mod:`.path_codec`.
"""
import os


def get_include() -> str:
    """Return the folder of the C headers shared by the compiled kernels.

    ``#include <pantograph_common/fast_pair.h>`` and ``<pantograph_common/kernel_type.h>``, as
    ``numpy.get_include()`` for numpy's.
    """
    return os.path.join(os.path.dirname(os.path.abspath(__file__)), "include")
