from setuptools import setup

package_name = "pantograph_example_controller"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    package_data={package_name: ["parameters.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Pantograph stack maintainers",
    maintainer_email="pantograph@example.org",
    description="An example controller plugin for the pantograph controller node.",
    license="Apache-2.0",
    entry_points={
        # the name after which `ros2 param set /pantograph/controller controller example_p` selects it
        "pantograph.controllers": ["example_p = pantograph_example_controller.law:ExampleP"],
    },
)
