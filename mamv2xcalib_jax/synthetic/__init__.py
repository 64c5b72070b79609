"""The embedded synthetic V2X benchmark: procedural intersections seen by a roadside camera and a vehicle LiDAR."""
