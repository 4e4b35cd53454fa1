"""USD I/O for warp_boxloco (scenes in, animation out) and pyvista previews. Not related to `pxr` itself."""
