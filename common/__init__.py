"""What the simulated world, the flight stack, the MAVLink side and the ground station
share without depending on each other: the records passed between the parts (``records``),
rotations, geodesy, the standard atmosphere and the parameter-file format."""
