"""Pictures of oclwarp runs: rerun (3-D wire motion, force traces) and pyvista (static renders)."""
