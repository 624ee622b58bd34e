"""Blender scene <-> Model: gathering a rig into a Model, building a scene from one, meshes, frames, limits, checks and export."""
