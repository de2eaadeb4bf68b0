from setuptools import Extension, find_packages, setup

# The compiled per-tick kernel (pantograph_control/_ccore.c: hand-written C, see its header). The Python code
# stays the reference and is used where the extension is not built. -ffp-contract=off: no fused
# multiply-add, so the kernel rounds exactly as the Python reference does (bit-for-bit agreement).
try:
    import numpy
    _include = [numpy.get_include()]
except ImportError:  # numpy is in requirements.lock; without it the package is pure Python
    _include = None
ext_modules = [] if _include is None else [
    Extension("pantograph_control._ccore", ["pantograph_control/_ccore.c"], include_dirs=_include,
              extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c11"]),
    # the MPC's per-solve kernel (pantograph_control/_cmpc.c; mpc.py's numpy form is the reference)
    Extension("pantograph_control._cmpc", ["pantograph_control/_cmpc.c"], include_dirs=_include,
              extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c11"]),
]

package_name = "pantograph_control"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", ["config/pantograph.yaml", "config/fastdds_discovery.xml"]),
    ],
    package_data={package_name: ["parameters/*.yaml"]},
    install_requires=["setuptools"],
    ext_modules=ext_modules,
    zip_safe=False,
    maintainer="Pantograph stack maintainers",
    maintainer_email="pantograph@example.org",
    description=(
        'Model analysis and controller/observer design, observers, controllers and MPC, identification, the observer and controller nodes, recording, analysis and bringup.'
    ),
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "main_job = pantograph_control.main_job:main",
            "robustness = pantograph_control.robustness:main",
            "bringup = pantograph_control.bringup:main",
            "design = pantograph_control.design_cli:main",
            "open_loop = pantograph_control.open_loop_node:main",
            "observer = pantograph_control.observer_node:main",
            "controller = pantograph_control.controller_node:main",
            "recorder = pantograph_control.recorder_node:main",
            "analyze = pantograph_control.analyze:main",
            "identify = pantograph_control.identify:main",
        ],
        # the report's controllers and observers, registered as any package registers its own
        # (pantograph_control.plugins): the name is what the nodes' controller / observer select
        "pantograph.controllers": [
            "p = pantograph_control.builtin_plugins:P",
            "pv = pantograph_control.builtin_plugins:PV",
            "state_feedback_place = pantograph_control.builtin_plugins:StateFeedbackPlace",
            "state_feedback_lq = pantograph_control.builtin_plugins:StateFeedbackLQ",
            "mpc = pantograph_control.builtin_plugins:MPC",
        ],
        "pantograph.observers": [
            "derivative = pantograph_control.builtin_plugins:Derivative",
            "luenberger = pantograph_control.builtin_plugins:Luenberger",
            "kalman = pantograph_control.builtin_plugins:Kalman",
        ],
    },
)
