from setuptools import find_packages, setup

package_name = "pantograph_common"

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
        "The lab report's constants, the plant model of the two SRV02 joints (continuous and "
        "delayed-ZOH discrete) and the pure closed-loop core; no ROS import."
    ),
    license="Apache-2.0",
    tests_require=["pytest"],
)
