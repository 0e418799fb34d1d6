"""The Qt desktop application. The only package of the studio that imports Qt."""
