"""What runs in the scan2sim Python outside Blender (simulators, mesh pipeline, validation) and its jobs."""
