"""The virtual rig: a procedural subject, expressions, cameras and lights, rendered into complete
synthetic capture sessions with their ground truth. Imports no Qt."""
