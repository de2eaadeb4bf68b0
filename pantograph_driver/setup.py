from setuptools import find_packages, setup

package_name = "pantograph_driver"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Pantograph stack maintainers",
    maintainer_email="pantograph@example.org",
    description=(
        'The servo driver node (the one node that owns servo I/O), its safety layer, and hardware backends (Quanser HIL).'
    ),
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "driver = pantograph_driver.driver_node:main",
        ],
        "pantograph.backends": [
            "quanser = pantograph_driver.quanser_backend:QuanserBackend",
        ],
    },
)
