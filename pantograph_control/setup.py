"""Package metadata is in setup.cfg; this file adds the compiled per-tick kernels.

pantograph_control/_ccore.c (observers, linear laws) and _cmpc.c (the MPC's per-solve vector
part) are hand-written C (see their headers); the Python code stays the reference.
-ffp-contract=off: no fused multiply-add, so the kernels round exactly as the Python reference does.
"""
import numpy
from setuptools import Extension, setup

FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c11"]
setup(ext_modules=[
    Extension(f"pantograph_control.{name}", [f"pantograph_control/{name}.c"],
              include_dirs=[numpy.get_include()], extra_compile_args=FLAGS)
    for name in ("_ccore", "_cmpc")])
