"""The harbour: harbour files (and the shipped ones), approach regions, polygon geometry, the spatial index and the pymunk contact layer."""
