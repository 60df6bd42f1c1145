"""The hardware layer: device interfaces, real drivers and the simulator that implements the same interfaces."""
