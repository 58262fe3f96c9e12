"""sim3d: the simulated world: scenes, terrain meshes, cameras, RGB-D rendering, flight."""
