"""USD I/O for warp_boxloco (scenes in, animation out) and pyvista previews. Not related to `pxr` itself.

Modules: `scene` (UsdPhysics scene stages <-> `warp_boxloco.scene.Scene`; `python -m usd.scene new|check|show`),
`validate` (UsdValidation + project checks), `examples` (example scenes), `animation` (Xform and UsdSkel
export of a `warp_boxloco.recording.Recording`; `python -m usd.animation`), `bvh` (BVH beside it), `recorder`
(UsdRecorder, PyvistaPreview), `preview` (`python -m usd.preview ANIM.usd --out x.mp4|.gif|.png`), `meshes`,
`demo` (`python -m usd.demo`: plan a scene and export a kinematic preview of the plan).
"""
