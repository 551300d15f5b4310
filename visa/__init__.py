"""The VISA rendering processor (sec. 3-6), stage by stage in its integer
arithmetic: the parameter set, the scanline initializer and pixel
coordinate calculator (XYZ pipeline), the normal vector shader with its
reflectance-map lookup and the HLS->RGB table (RGB pipeline), the Z-filter
with its frame counter memory, the eight-bank frame buffer, screen-door
transparency, and the dedicated setup processor of sec. 7's what-if.

    fixedpoint.py   every fixed-point width
    paramset.py extension.py shading.py             what a triangle brings
    scanline.py normal_shader.py hls.py zfilter.py framebuffer.py screendoor.py
                    the stages' scalar references; reference.py chains them
    renderer.py     the rendering processor on the fast path (fast/, numba)
    node.py         a VISA of a run: deliveries in arrival order, its timeline
    setupproc.py    the dedicated setup processor's timing

It imports nothing else of the project.
"""
