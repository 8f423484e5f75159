"""Maps built from readings: the response grid, its batching, unbounded tiles, merging,
free space from coverage, and diagnostic layers."""
