<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pantograph_example_controller</name>
  <version>0.1.0</version>
  <description>An example controller plugin in a package of its own (README "Write your own controller"; tests/test_controller_plugins.py selects it at run time).</description>
  <maintainer email="pantograph@example.org">Pantograph stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>pantograph_control</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
