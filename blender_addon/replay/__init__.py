"""Run logs as keyframes on the rig, F-curves and the viewport overlays (forces, centre of mass, support polygon)."""
