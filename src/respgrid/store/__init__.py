"""State files: the versioned, checksummed ``.npz`` format and a grid's state in it.

Below the mapper: these are free functions over arrays and value objects, so the grid
classes delegate to them and nothing here imports a grid class.
"""
