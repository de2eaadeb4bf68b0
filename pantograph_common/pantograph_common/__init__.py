"""What every pantograph package may depend on: the report's constants (:mod:`.report`), the plant
model (:mod:`.model`) and the pure closed-loop core (:mod:`.loop`). No ROS import."""
