"""Objects the robot manipulates: meshes with convex collision pieces, and built-in sets."""

from vbes.objects.model import ObjectModel, default_objects, primitive_object

__all__ = ["ObjectModel", "default_objects", "primitive_object"]
