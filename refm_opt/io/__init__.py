"""File formats: BVH and glTF/GLB readers and writers, atomic output."""
