from setuptools import find_packages, setup

NAME = "pantograph_common"
setup(
    name=NAME, version="0.1.0", packages=find_packages(exclude=["test"]),
    data_files=[("share/ament_index/resource_index/packages", [f"resource/{NAME}"]),
                (f"share/{NAME}", ["package.xml"])],
    install_requires=["setuptools"], zip_safe=True, tests_require=["pytest"], license="Apache-2.0",
    maintainer="Pantograph stack maintainers", maintainer_email="pantograph@example.org",
    description=("The lab report's constants, the plant model of the two SRV02 joints (continuous "
                 "and delayed-ZOH discrete) and the pure closed-loop core; no ROS import."),
)
