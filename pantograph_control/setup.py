"""Package metadata is in setup.cfg; this file adds the compiled per-tick kernels.

pantograph_control/_ccore.c (observers, linear laws) and _cmpc.c (the MPC's per-solve vector
part) are hand-written C (see their headers); the Python code stays the reference. Their shared
helpers are pantograph_common's C headers (pantograph_common.get_include()).
-ffp-contract=off: no fused multiply-add, so the kernels round exactly as the Python reference
does.
"""
import glob
import os

import numpy
import pantograph_common
from setuptools import Extension, setup

# pantograph_common is a build dependency: colcon built it first and put it on the path;
# a change of a shared header rebuilds the kernels
HEADERS = glob.glob(os.path.join(pantograph_common.get_include(), "pantograph_common", "*.h"))


FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c11"]
setup(ext_modules=[
    Extension(f"pantograph_control.{name}", [f"pantograph_control/{name}.c"],
              include_dirs=[numpy.get_include(), pantograph_common.get_include()], depends=HEADERS,
              extra_compile_args=FLAGS)
    for name in ("_ccore", "_cmpc")])
