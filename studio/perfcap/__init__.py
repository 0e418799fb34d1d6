"""Performance capture (issue 11, first slice): from the merged mesh per flash to compatible meshes,
two textures in one UV atlas, chromophore maps and exports, per flash of every take.

    reference  the neutral take's first good mesh, cleaned, holes filled, a UV atlas (xatlas)
    track      compatible meshes: the reference moved onto each flash's surface (normal
               projection, Laplacian-regularised; optical-flow tracking is the next step)
    atlas      the atlas rasterised once: texel → triangle and barycentric weights
    texture    clear and filtered textures per flash, contribution and validity maps
    maps       the chromophore maps per flash through the contributing pair's model
    export     OBJ + MTL per flash, one time-sampled USD mesh per take
    steps      the engine step over a session's take, its artifacts

Qt-free; never reads the virtual rig (import contracts in pyproject.toml).
"""
