"""Pipeline: a content-addressed job engine, the paper's stages, local and Ray backends."""
