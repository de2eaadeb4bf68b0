"""Package metadata is in setup.cfg; this file adds the compiled per-tick kernel.

pantograph_sim/_cplant.c is hand-written C (see its header); the Python code stays the reference.
-ffp-contract=off: no fused multiply-add, so the kernel rounds exactly as the Python reference does.
"""
import numpy
from setuptools import Extension, setup

setup(ext_modules=[Extension(
    "pantograph_sim._cplant", ["pantograph_sim/_cplant.c"], include_dirs=[numpy.get_include()],
    extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c11"])])
