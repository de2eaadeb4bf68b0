from setuptools import Extension, find_packages, setup

# The compiled per-tick kernel (pantograph_sim/_cplant.c: hand-written C, see its header). The Python code
# stays the reference and is used where the extension is not built. -ffp-contract=off: no fused
# multiply-add, so the kernel rounds exactly as the Python reference does (bit-for-bit agreement).
try:
    import numpy
    _include = [numpy.get_include()]
except ImportError:  # numpy is in requirements.lock; without it the package is pure Python
    _include = None
ext_modules = [] if _include is None else [
    Extension("pantograph_sim._cplant", ["pantograph_sim/_cplant.c"], include_dirs=_include,
              extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c11"]),
]

package_name = "pantograph_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    ext_modules=ext_modules,
    zip_safe=False,
    maintainer="Pantograph stack maintainers",
    maintainer_email="pantograph@example.org",
    description=(
        'Pantograph plant model (motors, delay, dead zone, saturation, quantisation, noise, disturbances) and the simulator backend of the servo driver.'
    ),
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "simulator = pantograph_sim.simulator_node:main",
        ],
        "pantograph.backends": [
            "sim = pantograph_sim.sim_backend:SimBackend",
        ],
    },
)
