"""Package metadata is in setup.cfg; this file adds the compiled per-tick kernel.

pantograph_sim/_cplant.c is hand-written C (see its header); the Python code stays the reference.
Its shared helpers are pantograph_common's C headers (pantograph_common.get_include()).
-ffp-contract=off: no fused multiply-add, so the kernel rounds exactly as the Python reference
does.
"""
import glob
import os

import numpy
import pantograph_common
from setuptools import Extension, setup

# pantograph_common is a build dependency: colcon built it first and put it on the path
# a change rebuilds
HEADERS = glob.glob(os.path.join(pantograph_common.get_include(), "pantograph_common", "*.h"))


setup(ext_modules=[Extension(
    "pantograph_sim._cplant", ["pantograph_sim/_cplant.c"],
    include_dirs=[numpy.get_include(), pantograph_common.get_include()], depends=HEADERS,
    extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c11"])])
