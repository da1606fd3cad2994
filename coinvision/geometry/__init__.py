"""Pure geometry on arrays: ellipse fitting, disk normals from ellipses, plane fits."""
