"""The MANNA nodes' work (sec. 2, 4): the scene (objects, materials,
camera path, views), geometry (transform, back-face cull, clip, project),
triangle setup into VISA's parameter sets, the reflectance maps and their
slot plan, and the node: its face share, cost model and link messages.

    mesh/        meshes: OBJ, PLY, built-in shapes
    objects.py scene.py camera.py camerapath.py channels.py   the scene and its views
    transform.py cull.py clip.py geometry.py                  geometry (scalar reference)
    setup.py extend.py subdivide.py pipeline.py               parameter sets
    reflectance.py rmplan.py                                  reflectance maps
    costmodel.py node.py                                      the node: i860 cycles, messages
    fast/        the numba fast path of geometry and setup

It imports `visa` (the parameter set's layout) and `network`, nothing above.
"""
