"""From a microCT stack (or a label volume) to watertight, decimated body parts
with inertials, and from parts plus a rig spec to a scan2sim Model.

Stages, each a plain function usable alone: volume.read_volume -> binarize.binarize
-> surface.part_surfaces / surface.marching_cubes_chunked -> clean -> decimate ->
repair -> inertials -> rig.build_model. pipeline.mesh_volume and build.build_model_dir
chain them for `scan2sim mesh` and `scan2sim build`."""
